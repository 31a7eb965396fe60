//! `dfr serve`: the read-only trend explorer in the browser (the work is `dfr_serve`).

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;

use clap::Args;

use super::Context;

/// Options of `dfr serve`.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// The port to listen on (0: a free one, printed).
    #[arg(long, default_value_t = 8080)]
    pub port: u16,
    /// The address to listen on; an address other than a loopback one is served only when
    /// given here explicitly (anyone who reaches it can read the workspace).
    #[arg(long, value_name = "ADDR")]
    pub bind: Option<IpAddr>,
    /// A study report to show (a folder `dfr experiment --report` wrote; repeatable).
    #[arg(long = "report", value_name = "DIR")]
    pub reports: Vec<PathBuf>,
}

/// Runs `dfr serve` until the process is stopped.
pub async fn run(ctx: &Context, args: ServeArgs) -> anyhow::Result<()> {
    let ip = args.bind.unwrap_or(IpAddr::V4(Ipv4Addr::LOCALHOST));
    dfr_serve::check_bind(ip, args.bind.is_some())?;
    if !ip.is_loopback() {
        eprintln!("warning: serving {} to every host that can reach {ip}", ctx.workspace.display());
    }
    let addr = SocketAddr::new(ip, args.port);
    dfr_serve::serve(&ctx.workspace, &args.reports, addr, |bound| {
        println!("listening on http://{bound}")
    })
    .await?;
    Ok(())
}
