//! One module per `dfr` subcommand.

use std::path::PathBuf;

use dfr_store::Workspace;

pub mod completions;
pub mod datasets;
pub mod demo;
pub mod doctor;
pub mod experiment;
pub mod features;
pub mod import;
pub mod mine;
pub mod model;
pub mod plot;
pub mod plugins;
pub mod run;
pub mod runs;
pub mod serve;
pub mod simulate;
pub mod sql;
pub mod trends;
pub mod watch;

/// What every command gets from the global options.
#[derive(Debug)]
pub struct Context {
    /// The workspace folder.
    pub workspace: PathBuf,
    /// Plugin folders given with `--plugin-dir`, in order.
    pub plugin_dirs: Vec<PathBuf>,
}

impl Context {
    /// The workspace of a command that reads `what` (a dataset, a run), or an error that says
    /// it is missing because the workspace has no catalog yet.
    pub async fn workspace_holding(
        &self,
        what: impl std::fmt::Display,
    ) -> anyhow::Result<Workspace> {
        Ok(dfr_app::workspace::holding(&self.workspace, what).await?)
    }
}
