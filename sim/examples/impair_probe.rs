//! Prints what this host supports for link impairment and which kernel backend the
//! simulator would use:  cargo run -p meshslam-sim --example impair_probe

use meshslam_sim::impair::{BackendKind, probe};

fn main() {
    let p = probe();
    println!("{p}");
    match p.best_kernel_backend() {
        Some(kind) => println!("kernel backend: {kind:?}"),
        None => println!(
            "kernel backend: none (netem: {}; nft+tbf: {}); using {:?}",
            p.supports(BackendKind::Netem).err().unwrap_or_default(),
            p.supports(BackendKind::NftTbf).err().unwrap_or_default(),
            BackendKind::Userspace
        ),
    }
}
