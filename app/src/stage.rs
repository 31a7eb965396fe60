//! One plugin stage run on a stored dataset's panel (`dfr plugins run`): a plugin tried on its
//! own, outside a pipeline. A fitted stage is fitted on the panel first (it reads the split
//! column for its train rows), then applied to the whole panel; its output table streams back
//! to the caller, to be written to a file or shown.

use std::path::Path;

use dfr_host::plugin_host::{Discovery, PluginOutput};
use dfr_plugin_sdk::TableKind;
use dfr_store::Workspace;
use serde_json::{Map, Value};

use crate::error::{Result, bail};

/// What a stage gave: its output table's kind and the table itself, as a stream.
#[derive(Debug)]
pub struct StageRun {
    /// The kind of table the plugin declares it writes.
    pub kind: TableKind,
    /// The output, read batch by batch.
    pub output: PluginOutput,
}

/// Runs plugin `name` with `params` (checked by the host against what it declares) on dataset
/// `dataset` of the workspace at `root`.
pub async fn run_stage(
    root: &Path,
    plugins: &Discovery,
    name: &str,
    dataset: &str,
    params: &Map<String, Value>,
) -> Result<StageRun> {
    let library = plugins.get(name)?;
    let Some(ws) = Workspace::open_existing(root).await? else {
        bail!("no dataset named '{dataset}': workspace {} has no catalog", root.display());
    };
    let fit_input = ws.panel_batches(dataset).await;
    let apply_input = ws.panel_batches(dataset).await;
    ws.close().await;
    let mut stage = library.instantiate(params)?;
    if library.metadata().fitted {
        stage.fit(fit_input?)?;
    }
    let output = stage.apply(apply_input?)?;
    Ok(StageRun { kind: library.metadata().output, output })
}
