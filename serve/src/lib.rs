//! `dfr serve`: a read-only trend explorer over a workspace, in the browser. An axum router
//! answers a JSON API under `/api/` (the rows of the CLI's `--json` outputs, from the same
//! `dfr_app` calls) and serves the explorer's pages, whose HTML, JavaScript and CSS are embedded
//! in the binary (no CDN: it works offline) and draw every figure as SVG from that JSON.
//!
//! Safety: nothing it does writes to the workspace; no part of a request is made into a file
//! path (runs are ids, reports and figures are names compared with a listing); bad parameters
//! are a 400 with the message the CLI would print; and it binds the loopback address unless
//! told otherwise ([`check_bind`]). See docs/serve.md.

mod api;
mod assets;

use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use dfr_store::Workspace;

pub use api::router;

/// What the explorer serves: an open workspace (only read) and the study reports given.
#[derive(Debug)]
pub struct Explorer {
    /// The workspace.
    pub ws: Workspace,
    /// The study reports (`dfr serve --report DIR`).
    pub reports: Vec<dfr_app::explore::ReportEntry>,
}

/// Why the explorer could not be served.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The workspace has no catalog: nothing to explore (and serving never creates one).
    #[error(
        "workspace {} has no catalog: nothing to serve (make one with `dfr import FILE` or `dfr simulate mira`)",
        .0.display()
    )]
    NoCatalog(PathBuf),
    /// A non-loopback address that was not asked for explicitly.
    #[error(
        "refusing to serve on {0}, which is not a loopback address, without --bind given explicitly"
    )]
    NotLoopback(IpAddr),
    /// The address could not be bound.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// The workspace's catalog could not be opened.
    #[error(transparent)]
    Store(#[from] dfr_store::StoreError),
    /// A report folder is not one.
    #[error(transparent)]
    App(#[from] dfr_app::AppError),
    /// The server stopped with an error.
    #[error("the server stopped: {0}")]
    Serve(std::io::Error),
}

/// Refuses a non-loopback address unless it was given explicitly (`--bind`): the explorer
/// shows the whole workspace to whoever reaches it, so it is exposed only when asked.
pub fn check_bind(ip: IpAddr, explicit: bool) -> Result<(), ServeError> {
    if ip.is_loopback() || explicit { Ok(()) } else { Err(ServeError::NotLoopback(ip)) }
}

/// Opens the workspace at `root` (which must have a catalog) and the study reports in
/// `reports` (folders written by `dfr experiment --report`), binds `addr` (port 0: a free
/// one), calls `listening` with the address bound, and serves until the process is
/// interrupted (Ctrl-C) or terminated (SIGTERM); then the requests under way finish and the
/// catalog is closed cleanly, leaving the workspace as it was.
pub async fn serve(
    root: &Path,
    reports: &[PathBuf],
    addr: SocketAddr,
    listening: impl FnOnce(SocketAddr),
) -> Result<(), ServeError> {
    let reports = dfr_app::explore::open_reports(reports)?;
    let Some(ws) = Workspace::open_existing(root).await? else {
        return Err(ServeError::NoCatalog(root.into()));
    };
    let ws = Arc::new(Explorer { ws, reports });
    let listener = match tokio::net::TcpListener::bind(addr).await {
        Ok(l) => l,
        Err(source) => return Err(close(ws, ServeError::Bind { addr, source }).await),
    };
    let bound = match listener.local_addr() {
        Ok(a) => a,
        Err(source) => return Err(close(ws, ServeError::Bind { addr, source }).await),
    };
    listening(bound);
    let served = axum::serve(listener, router(ws.clone()))
        .with_graceful_shutdown(stopped())
        .await
        .map_err(ServeError::Serve);
    // The catalog is closed even if a connection's task still holds the router's handle.
    ws.ws.close().await;
    served
}

/// Closes the workspace and returns `e`.
async fn close(ws: Arc<Explorer>, e: ServeError) -> ServeError {
    ws.ws.close().await;
    e
}

/// Resolves when the process is asked to stop: Ctrl-C, or SIGTERM on Unix.
async fn stopped() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_loopback_is_served_unless_asked() {
        let lan: IpAddr = "192.168.1.5".parse().expect("an address");
        let any: IpAddr = "0.0.0.0".parse().expect("an address");
        assert!(check_bind("127.0.0.1".parse().expect("an address"), false).is_ok());
        assert!(check_bind("::1".parse().expect("an address"), false).is_ok());
        let e = check_bind(lan, false).expect_err("refused");
        assert!(e.to_string().contains("192.168.1.5, which is not a loopback address"), "{e}");
        assert!(check_bind(any, false).is_err());
        assert!(check_bind(any, true).is_ok());
    }
}
