//! The plugins found on the search path, described for every front end: each plugin's
//! metadata (name, version, kind, ABI, tables in and out, parameters with their defaults and
//! ranges), where it was found, its checksum and the copies of the same name it shadows.

use dfr_host::plugin_host::Discovery;
use serde_json::{Value, json};

/// One JSON object per plugin found, in search-path order (what `dfr plugins --json` prints).
pub fn listing(found: &Discovery) -> Vec<Value> {
    found
        .plugins
        .iter()
        .map(|p| {
            let m = p.library.metadata();
            let shadows: Vec<String> = found
                .shadowed
                .iter()
                .filter(|s| s.name == m.name)
                .map(|s| s.path.display().to_string())
                .collect();
            json!({
                "name": m.name,
                "version": m.version,
                "kind": m.kind,
                "abi_version": m.abi_version,
                "description": m.description,
                "input": m.input,
                "output": m.output,
                "fitted": m.fitted,
                "path": p.library.path().display().to_string(),
                "found_in": p.origin.name(),
                "sha256": p.library.sha256(),
                "parameters": m.parameters,
                "shadows": shadows,
            })
        })
        .collect()
}
