use std::time::{Duration, SystemTime};

use super::*;

fn now() -> SystemTime {
    SystemTime::UNIX_EPOCH + Duration::from_secs(1_800_000_000)
}

fn parse(path: &Path) -> (String, String, bool, i64) {
    let pem = fs::read(path).unwrap();
    let der = parse_cert_pem(path, &pem).unwrap();
    let (_, cert) = x509_parser::parse_x509_certificate(&der).unwrap();
    let cn = |n: &x509_parser::x509::X509Name<'_>| {
        n.iter_common_name()
            .next()
            .unwrap()
            .as_str()
            .unwrap()
            .to_owned()
    };
    (
        cn(cert.subject()),
        cn(cert.issuer()),
        cert.is_ca(),
        cert.validity().not_after.timestamp(),
    )
}

#[cfg(unix)]
fn mode(path: &Path) -> u32 {
    use std::os::unix::fs::PermissionsExt as _;
    fs::metadata(path).unwrap().permissions().mode() & 0o777
}

#[test]
fn init_then_issue_every_kind_of_node() {
    let dir = tempfile::tempdir().unwrap();
    let ca_dir = dir.path().join("ca");
    let ca = init_ca(&ca_dir, &CaOptions::default(), now()).unwrap();
    let (cn, issuer, is_ca, _) = parse(&ca.cert);
    assert_eq!(
        (cn.as_str(), issuer.as_str(), is_ca),
        (DEFAULT_CA_NAME, DEFAULT_CA_NAME, true)
    );
    #[cfg(unix)]
    assert_eq!(mode(&ca.key), 0o600);

    let out = dir.path().join("nodes");
    for (identity, want) in [
        (Identity::Robot(3), "robot-3"),
        (Identity::Relay(1), "relay-1"),
        (Identity::Console("ops".into()), "console-ops"),
    ] {
        let w = issue(&ca_dir, &out, &identity, &IssueOptions::default(), now()).unwrap();
        assert_eq!(w.common_name, want);
        assert_eq!(w.cert, out.join(format!("{want}.crt")));
        let (cn, issuer, is_ca, _) = parse(&w.cert);
        assert_eq!(cn, want);
        assert_eq!(issuer, DEFAULT_CA_NAME);
        assert!(!is_ca);
        assert_eq!(cert_common_name(&w.cert).unwrap(), want);
        #[cfg(unix)]
        assert_eq!(mode(&w.key), 0o600);
        assert!(fs::read_to_string(&w.key).unwrap().contains("PRIVATE KEY"));
    }
    // No temp files left behind.
    let leftovers: Vec<_> = fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn existing_files_are_kept_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    init_ca(dir.path(), &CaOptions::default(), now()).unwrap();
    let before = fs::read(dir.path().join(CA_KEY_FILE)).unwrap();
    let err = init_ca(dir.path(), &CaOptions::default(), now()).unwrap_err();
    assert!(matches!(err, PkiError::Exists { .. }), "{err}");
    assert!(err.to_string().contains("--force"), "{err}");
    assert_eq!(fs::read(dir.path().join(CA_KEY_FILE)).unwrap(), before);
    let forced = CaOptions {
        force: true,
        ..CaOptions::default()
    };
    init_ca(dir.path(), &forced, now()).unwrap();
    assert_ne!(fs::read(dir.path().join(CA_KEY_FILE)).unwrap(), before);

    issue(
        dir.path(),
        dir.path(),
        &Identity::Robot(1),
        &IssueOptions::default(),
        now(),
    )
    .unwrap();
    let err = issue(
        dir.path(),
        dir.path(),
        &Identity::Robot(1),
        &IssueOptions::default(),
        now(),
    )
    .unwrap_err();
    assert!(matches!(err, PkiError::Exists { .. }), "{err}");
}

#[test]
fn bad_inputs_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    // No CA yet.
    let err = issue(
        dir.path(),
        dir.path(),
        &Identity::Robot(1),
        &IssueOptions::default(),
        now(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("ca.crt"), "{err}");
    assert_eq!(cli::exit_code(&err), 2);
    init_ca(dir.path(), &CaOptions::default(), now()).unwrap();
    for (identity, needle) in [
        (Identity::Robot(0), "start at 1"),
        (Identity::Relay(0), "start at 1"),
        (Identity::Console(String::new()), "empty"),
        (Identity::Console("a b".into()), "A-Z"),
        (Identity::Console("x".repeat(33)), "longer"),
    ] {
        let err = issue(
            dir.path(),
            dir.path(),
            &identity,
            &IssueOptions::default(),
            now(),
        )
        .unwrap_err();
        assert!(err.to_string().contains(needle), "{identity:?}: {err}");
    }
    let zero_days = IssueOptions {
        days: 0,
        ..IssueOptions::default()
    };
    let err = issue(
        dir.path(),
        dir.path(),
        &Identity::Robot(2),
        &zero_days,
        now(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("days"), "{err}");

    // A CA key that is not the CA certificate's.
    let other = tempfile::tempdir().unwrap();
    init_ca(other.path(), &CaOptions::default(), now()).unwrap();
    fs::copy(other.path().join(CA_KEY_FILE), dir.path().join(CA_KEY_FILE)).unwrap();
    let err = issue(
        dir.path(),
        dir.path(),
        &Identity::Robot(2),
        &IssueOptions::default(),
        now(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("does not belong"), "{err}");

    // A node certificate is not a CA.
    let nodes = tempfile::tempdir().unwrap();
    let w = issue(
        other.path(),
        nodes.path(),
        &Identity::Robot(2),
        &IssueOptions::default(),
        now(),
    )
    .unwrap();
    fs::copy(&w.cert, nodes.path().join(CA_CERT_FILE)).unwrap();
    fs::copy(&w.key, nodes.path().join(CA_KEY_FILE)).unwrap();
    let err = issue(
        nodes.path(),
        nodes.path(),
        &Identity::Robot(3),
        &IssueOptions::default(),
        now(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("not a CA"), "{err}");

    // Garbage instead of a certificate.
    fs::write(nodes.path().join(CA_CERT_FILE), "hello").unwrap();
    let err = issue(
        nodes.path(),
        nodes.path(),
        &Identity::Robot(3),
        &IssueOptions::default(),
        now(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("PEM"), "{err}");
}

#[test]
fn node_certificates_never_outlive_their_ca() {
    let dir = tempfile::tempdir().unwrap();
    let short_ca = CaOptions {
        days: 10,
        ..CaOptions::default()
    };
    let ca = init_ca(dir.path(), &short_ca, now()).unwrap();
    let w = issue(
        dir.path(),
        dir.path(),
        &Identity::Relay(2),
        &IssueOptions::default(),
        now(),
    )
    .unwrap();
    let (_, _, _, ca_end) = parse(&ca.cert);
    let (_, _, _, node_end) = parse(&w.cert);
    assert!(node_end <= ca_end, "{node_end} > {ca_end}");
    assert_eq!(w.not_after, ca.not_after.min(w.not_after));
}
