//! `meshslam-sim world ...`: generate sites and write them as map_server YAML + PNG with
//! their TOML sidecar.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use super::generate::{SHIPPED, WorldKind, generate};
use super::save_site;

#[derive(Debug, Args)]
pub struct WorldArgs {
    #[command(subcommand)]
    pub command: WorldCommand,
}

#[derive(Debug, Subcommand)]
pub enum WorldCommand {
    /// Generate one site: <out>/<name>.yaml, .png and .toml.
    Generate {
        #[arg(long, value_enum)]
        kind: WorldKind,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Directory to write into (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// File stem and site name (default: the kind's name).
        #[arg(long)]
        name: Option<String>,
    },
    /// Regenerate the example worlds shipped in sim/worlds (small, office, collapsed).
    Shipped {
        #[arg(long, default_value_os_t = super::generate::shipped_dir())]
        out: PathBuf,
    },
}

/// Runs a `world` subcommand; returns the YAML paths written.
///
/// # Errors
/// Generation failures and unwritable files.
pub fn run(args: &WorldArgs) -> anyhow::Result<Vec<PathBuf>> {
    let jobs: Vec<(String, WorldKind, u64, PathBuf)> = match &args.command {
        WorldCommand::Generate {
            kind,
            seed,
            out,
            name,
        } => {
            let name = name.clone().unwrap_or_else(|| kind_name(*kind).to_owned());
            vec![(name, *kind, *seed, out.clone())]
        }
        WorldCommand::Shipped { out } => SHIPPED
            .iter()
            .map(|&(stem, kind, seed)| (stem.to_owned(), kind, seed, out.clone()))
            .collect(),
    };
    let mut written = Vec::new();
    for (name, kind, seed, out) in jobs {
        std::fs::create_dir_all(&out).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
        let site = generate(kind, seed, &name)?;
        let yaml = save_site(&out, &name, &site)?;
        let [free, wall, rubble, _] = site.world.cell_counts();
        tracing::info!(
            "{}: {} x {} cells at {} m, free {free}, wall {wall}, rubble {rubble}, {} objects",
            yaml.display(),
            site.world.width(),
            site.world.height(),
            site.world.resolution_m(),
            site.marks.objects.len()
        );
        written.push(yaml);
    }
    Ok(written)
}

/// The command-line name of a kind.
#[must_use]
pub fn kind_name(kind: WorldKind) -> &'static str {
    match kind {
        WorldKind::Small => "small",
        WorldKind::Office => "office",
        WorldKind::Collapsed => "collapsed",
    }
}
