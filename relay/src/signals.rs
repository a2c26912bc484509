//! SIGINT / SIGTERM as a future, for the binaries' clean shutdown.

use tracing::{info, warn};

/// Resolves on the first SIGINT (Ctrl-C) or SIGTERM.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    r = tokio::signal::ctrl_c() => {
                        if let Err(err) = r { warn!(%err, "cannot listen for SIGINT"); }
                        info!("SIGINT: shutting down");
                    }
                    _ = term.recv() => info!("SIGTERM: shutting down"),
                }
                return;
            }
            Err(err) => warn!(%err, "cannot listen for SIGTERM; only SIGINT stops this process"),
        }
    }
    match tokio::signal::ctrl_c().await {
        Ok(()) => info!("SIGINT: shutting down"),
        // Without signals, never resolve (the process is stopped by its supervisor).
        Err(err) => {
            warn!(%err, "cannot listen for SIGINT");
            std::future::pending::<()>().await;
        }
    }
}
