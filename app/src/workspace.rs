//! Opening the workspace a call reads from: a call that reads a dataset or a run never creates
//! a workspace, so a missing catalog is said in terms of what was asked for.

use std::fmt::Display;
use std::path::Path;

use dfr_store::Workspace;

use crate::error::{Result, bail};

/// The workspace at `root`, which must hold `what` (a dataset, a run); an error that says
/// `what` is missing because the workspace has no catalog yet when there is none.
pub async fn holding(root: &Path, what: impl Display) -> Result<Workspace> {
    match Workspace::open_existing(root).await? {
        Some(ws) => Ok(ws),
        None => bail!("{what}: workspace {} has no catalog", root.display()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_missing_catalog_names_what_was_asked_for_and_creates_nothing() {
        let dir = tempfile::tempdir().expect("a temp dir");
        let e = holding(dir.path(), "no run 3").await.expect_err("no catalog");
        assert_eq!(
            e.to_string(),
            format!("no run 3: workspace {} has no catalog", dir.path().display())
        );
        assert!(!dir.path().join("catalog.sqlite").exists());
        Workspace::open_or_create(dir.path()).await.expect("created").close().await;
        holding(dir.path(), "no run 3").await.expect("opens").close().await;
    }
}
