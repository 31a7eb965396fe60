//! A study asked of the workspace at a folder (`dfr experiment`, `dfr demo`): the workspace is
//! opened for the study and closed after it, and the report is written when a folder is given.

use std::path::Path;

use dfr_host::plugin_host::Discovery;

use crate::error::Result;
use crate::progress::Progress;
use crate::study::{Protocol, Studies, Study, StudyRequest, run_study_with};

/// Runs the study of `request` with `protocol` on the workspace at `root` (`each` is told of
/// every dataset's study as it ends), then writes its report into `report` when given.
pub async fn run_at(
    root: &Path,
    plugins: &Discovery,
    request: &StudyRequest,
    protocol: Protocol,
    report: Option<&Path>,
    progress: &dyn Progress,
    each: &mut dyn FnMut(&Study),
) -> Result<Studies> {
    let first = request.datasets.first().map_or("", String::as_str);
    let ws = crate::workspace::holding(root, format!("no dataset named '{first}'")).await?;
    let studies = run_study_with(&ws, plugins, request, protocol, progress, each).await;
    ws.close().await;
    let studies = studies?;
    if let Some(dir) = report {
        crate::report::write(dir, &studies)?;
    }
    Ok(studies)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::FeatureOptions;
    use crate::progress::NoProgress;

    #[tokio::test]
    async fn a_study_of_a_workspace_with_no_catalog_names_the_dataset_and_writes_nothing() {
        let dir = tempfile::tempdir().expect("a temp dir");
        let request = StudyRequest {
            datasets: vec!["bm".into()],
            reps: 1,
            features: Vec::new(),
            classifiers: Vec::new(),
            keyed_by_classifier: false,
            hidden: Vec::new(),
            test_share: 0.25,
            options: FeatureOptions { timepoints: 10, resample: "pick".into(), theta: None },
        };
        let report = dir.path().join("report");
        let none = Discovery::search(&[]);
        let e = run_at(
            dir.path(),
            &none,
            &request,
            Protocol::Holdout,
            Some(&report),
            &NoProgress,
            &mut |_| {},
        )
        .await
        .expect_err("no catalog");
        assert!(e.to_string().starts_with("no dataset named 'bm': workspace"), "{e}");
        assert!(!report.exists() && !dir.path().join("catalog.sqlite").exists());
    }
}
