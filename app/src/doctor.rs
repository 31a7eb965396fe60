//! Checking a workspace (`dfr doctor`): the store's health check, and with `fix` its repair of
//! what is safe to repair followed by a second check, so that what is reported is what remains.
//! A catalog too damaged to open is what the check is for: it is reported as a problem, not
//! returned as an error.

use std::path::Path;

use dfr_store::{Health, Workspace};
use serde_json::{Value, json};

use crate::error::{Result, bail};

/// The workspace at `root`'s health (after repairs, with `fix`) and the repairs made, each said
/// in a sentence ("marked run 4 failed").
pub async fn check(root: &Path, fix: bool) -> Result<(Health, Vec<String>)> {
    match Workspace::open_existing(root).await {
        Ok(None) => bail!("workspace {} has no catalog: nothing to check", root.display()),
        Ok(Some(ws)) => {
            let mut health = ws.check().await;
            let mut repaired = Vec::new();
            if fix && let Ok(h) = &health {
                match ws.repair(h).await {
                    Ok(done) => repaired = done,
                    Err(e) => {
                        ws.close().await;
                        return Err(e.into());
                    }
                }
                health = ws.check().await;
            }
            ws.close().await;
            Ok((health?, repaired))
        }
        Err(e) => match Health::of_unopenable_catalog(&e) {
            Some(health) => Ok((health, Vec::new())),
            None => Err(e.into()),
        },
    }
}

/// A check's findings as one JSON object (what `dfr doctor --json` prints): the workspace,
/// whether it is healthy, the health's counts, problems and work in progress, and the repairs.
pub fn to_json(root: &Path, health: &Health, repaired: &[String]) -> Value {
    json!({
        "workspace": root.display().to_string(),
        "healthy": health.problems.is_empty(),
        "integrity": health.integrity,
        "datasets_checked": health.datasets_checked,
        "run_files_checked": health.run_files_checked,
        "runs_checked": health.runs_checked,
        "problems": health.problems,
        "in_progress": health.in_progress,
        "repaired": repaired,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_missing_workspace_is_an_error_and_a_new_one_is_healthy() {
        let dir = tempfile::tempdir().expect("a temp dir");
        let e = check(dir.path(), false).await.expect_err("no catalog");
        assert!(e.to_string().contains("has no catalog"), "{e}");
        Workspace::open_or_create(dir.path()).await.expect("a workspace").close().await;
        let (health, repaired) = check(dir.path(), true).await.expect("checked");
        assert!(health.problems.is_empty(), "{:?}", health.problems);
        assert!(repaired.is_empty());
        let report = to_json(dir.path(), &health, &repaired);
        assert_eq!(
            (report["healthy"].as_bool(), report["integrity"][0].as_str()),
            (Some(true), Some("ok"))
        );
    }
}
