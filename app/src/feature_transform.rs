//! A feature set fitted on one set of objects and applied to others: what a scikit-learn
//! transformer's `fit` and `transform` do (the Python package's `DfrTransformer`). The steps
//! are the feature set's own ([`matrix_steps`], the matrix `dfr features` writes); fitting
//! fits every fitted stage (the normaliser's ranges, the dFr filter's selection, PCA) on the
//! fitted objects only, and applying streams other objects through the fitted chain.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use dfr_core::Split;
use dfr_host::pipeline::{FittedChain, Step};
use dfr_host::plugin_host::Discovery;
use dfr_host::protocol::WithSplit;
use dfr_plugin_sdk::BatchReader;
use dfr_store::open_panel_file;
use serde_json::{Map, Value};

use crate::error::{Result, bail};
use crate::features::{FeatureOptions, Features, matrix_steps};

/// A feature set's chain, fitted.
#[derive(Debug)]
pub struct FeatureTransform {
    chain: FittedChain,
    features: String,
}

impl FeatureTransform {
    /// Fits `features` on every object of the dataset file `file` (`objects`: its ids and
    /// labels). `stage_params` sets parameters of the feature set's stages by plugin name (for
    /// example the dFr miner's `epsilon`); a plugin that is not among the stages, or that does
    /// not declare the parameter, is an error naming it.
    pub fn fit(
        plugins: &Discovery,
        file: &Path,
        objects: &[(String, String)],
        features: &Features,
        options: &FeatureOptions,
        stage_params: &[(String, Map<String, Value>)],
    ) -> Result<FeatureTransform> {
        let mut steps = matrix_steps(plugins, features, options)?;
        for (plugin, params) in stage_params {
            set_stage_params(&mut steps, plugin, params, features.name())?;
        }
        let source = panel_source(file, objects, Split::Train);
        let chain = FittedChain::fit_steps(&steps, &source)?;
        Ok(FeatureTransform { chain, features: features.name().to_string() })
    }

    /// The features of every object of the dataset file `file`, through the fitted chain:
    /// `object_id, label`, then the feature columns (the fitted selection and ranges, whatever
    /// these objects hold).
    pub fn apply(&mut self, file: &Path, objects: &[(String, String)]) -> Result<BatchReader> {
        let source = panel_source(file, objects, Split::Test);
        let stream = self.chain.stream(&source)?;
        let schema = stream.schema();
        if schema.fields().len() < 3 || schema.field(2).name() != "split" {
            bail!("feature set '{}' did not end in a features table", self.features);
        }
        let keep: Vec<usize> = (0..schema.fields().len()).filter(|&i| i != 2).collect();
        let projected = Arc::new(schema.project(&keep)?);
        let batches = stream.map(move |batch| batch.and_then(|b| b.project(&keep)));
        Ok(Box::new(arrow::array::RecordBatchIterator::new(batches, projected)))
    }
}

/// The panel of `file` with every object of `objects` in split `split`.
fn panel_source(
    file: &Path,
    objects: &[(String, String)],
    split: Split,
) -> impl Fn() -> std::result::Result<BatchReader, String> + use<> {
    let splits: Arc<HashMap<String, Split>> =
        Arc::new(objects.iter().map(|(id, _)| (id.clone(), split)).collect());
    let file = file.to_path_buf();
    move || {
        let reader = open_panel_file(&file).map_err(|e| e.to_string())?;
        Ok(Box::new(WithSplit::new(reader, splits.clone())) as BatchReader)
    }
}

/// Sets `params` on every stage of `steps` run by `plugin` (inside joined branches too).
fn set_stage_params(
    steps: &mut [Step],
    plugin: &str,
    params: &Map<String, Value>,
    features: &str,
) -> Result<()> {
    fn visit(steps: &mut [Step], plugin: &str, params: &Map<String, Value>) -> Result<usize> {
        let mut found = 0;
        for step in steps {
            match step {
                Step::Plugin(spec) | Step::Isolated(spec)
                    if spec.plugin.metadata().name == plugin =>
                {
                    let declared = &spec.plugin.metadata().parameters;
                    for (key, value) in params {
                        if !declared.iter().any(|p| &p.name == key) {
                            bail!("plugin '{plugin}' has no parameter '{key}'");
                        }
                        spec.params.insert(key.clone(), value.clone());
                    }
                    found += 1;
                }
                Step::Concat(branches) => {
                    for branch in branches {
                        found += visit(branch, plugin, params)?;
                    }
                }
                _ => {}
            }
        }
        Ok(found)
    }
    if visit(steps, plugin, params)? == 0 {
        bail!("feature set '{features}' has no stage '{plugin}' to set {params:?} on");
    }
    Ok(())
}
