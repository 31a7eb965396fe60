//! The crate `dfr plugins new` writes: a ready plugin of a kind (miner, filter, transform,
//! classifier) that builds out of any workspace against this SDK and passes `dfr plugins
//! check`. The CLI only parses its arguments and calls [`NewPlugin::write`].
//!
//! The crate is `Cargo.toml` (a `cdylib` + `rlib` named `dfr_plugin_<name>`, the SDK by path,
//! and an empty `[workspace]` so that no enclosing workspace claims it), `src/lib.rs` (the stage,
//! its parameters declared once, one unit test) and `.gitignore`. The sources of `src/lib.rs` are
//! the files of `plugins/sdk/templates/`, one per kind.

use std::path::{Path, PathBuf};

use crate::metadata::StageKind;

/// Why the crate could not be written.
#[derive(Debug, thiserror::Error)]
pub enum TemplateError {
    /// The name is not a usable plugin name.
    #[error(
        "'{0}' is not a usable plugin name: use lowercase letters, digits and '_' (starting with a letter)"
    )]
    Name(String),
    /// The folder exists and is not empty.
    #[error("{} exists and is not empty; choose another --out", .0.display())]
    Exists(PathBuf),
    /// Writing a file failed.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

/// A plugin crate to write.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NewPlugin {
    /// The plugin's name (its metadata name; the library is `libdfr_plugin_<name>.so`).
    pub name: String,
    /// Its kind.
    pub kind: StageKind,
    /// The SDK's folder, written into `Cargo.toml` as the path dependency.
    pub sdk: PathBuf,
}

/// The folder of this SDK's sources, as built (the default `--sdk`).
pub fn sdk_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

impl NewPlugin {
    /// A crate for plugin `name` of `kind` against the SDK at `sdk`; the name must be lowercase
    /// letters, digits and `_`, starting with a letter (it is the crate's, the library's and the
    /// metadata's name).
    pub fn new(name: &str, kind: StageKind, sdk: &Path) -> Result<Self, TemplateError> {
        let ok = name.chars().next().is_some_and(|c| c.is_ascii_lowercase())
            && name.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
        if !ok {
            return Err(TemplateError::Name(name.to_string()));
        }
        Ok(NewPlugin { name: name.to_string(), kind, sdk: sdk.to_path_buf() })
    }

    /// The library's file name on this platform (`libdfr_plugin_<name>.so` on Linux).
    pub fn library_file(&self) -> String {
        format!(
            "{}{}{}{}",
            std::env::consts::DLL_PREFIX,
            crate::LIBRARY_PREFIX,
            self.name,
            std::env::consts::DLL_SUFFIX
        )
    }

    /// The stage type's name: the plugin's name in CamelCase.
    fn type_name(&self) -> String {
        let mut out = String::new();
        for part in self.name.split('_').filter(|p| !p.is_empty()) {
            let mut chars = part.chars();
            if let Some(first) = chars.next() {
                out.push(first.to_ascii_uppercase());
                out.extend(chars);
            }
        }
        out
    }

    /// The files of the crate: (path relative to its folder, content).
    pub fn files(&self) -> Vec<(&'static str, String)> {
        let source = match self.kind {
            StageKind::Miner => include_str!("../templates/miner.rs"),
            StageKind::Filter => include_str!("../templates/filter.rs"),
            StageKind::Transform => include_str!("../templates/transform.rs"),
            StageKind::Classifier => include_str!("../templates/classifier.rs"),
        };
        let lib = source.replace("{{name}}", &self.name).replace("{{type}}", &self.type_name());
        // A TOML basic string: backslashes and quotes escaped.
        let sdk = self.sdk.display().to_string().replace('\\', "\\\\").replace('"', "\\\"");
        let cargo = format!(
            r#"[package]
name = "{name}"
version = "0.1.0"
edition = "2024"
description = "A dfr {kind} plugin"

[lib]
# The host loads lib{prefix}{name}.so; the rlib is for unit tests.
name = "{prefix}{name}"
crate-type = ["cdylib", "rlib"]

[dependencies]
dfr-plugin-sdk = {{ path = "{sdk}" }}

# Panics must unwind (the default): the SDK catches them at the boundary.
[profile.release]
panic = "unwind"

# This crate is a workspace of its own, so that no enclosing workspace (dfr's) claims it.
[workspace]
"#,
            name = self.name,
            kind = self.kind,
            prefix = crate::LIBRARY_PREFIX,
        );
        vec![("Cargo.toml", cargo), ("src/lib.rs", lib), (".gitignore", "/target\n".to_string())]
    }

    /// Writes the crate into `dir` (created; an existing folder must be empty). Returns the
    /// files written.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>, TemplateError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| TemplateError::Io { path, source }
        };
        if dir.exists() {
            let mut entries = std::fs::read_dir(dir).map_err(io(dir))?;
            if entries.next().is_some() {
                return Err(TemplateError::Exists(dir.to_path_buf()));
            }
        }
        let mut written = Vec::new();
        for (relative, content) in self.files() {
            let path = dir.join(relative);
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent).map_err(io(parent))?;
            }
            std::fs::write(&path, content).map_err(io(&path))?;
            written.push(path);
        }
        Ok(written)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_must_be_crate_library_and_metadata_names_at_once() {
        let sdk = Path::new("/sdk");
        for bad in ["", "It", "1x", "a-b", "a b", "é"] {
            assert!(
                matches!(NewPlugin::new(bad, StageKind::Miner, sdk), Err(TemplateError::Name(_))),
                "{bad}"
            );
        }
        let p = NewPlugin::new("my_miner2", StageKind::Miner, sdk).expect("valid");
        assert_eq!(p.type_name(), "MyMiner2");
        assert!(p.library_file().contains("dfr_plugin_my_miner2"));
    }

    #[test]
    fn every_kind_fills_its_template_and_stands_alone() {
        for kind in
            [StageKind::Miner, StageKind::Filter, StageKind::Transform, StageKind::Classifier]
        {
            let p = NewPlugin::new("it", kind, Path::new("/path/to \"sdk\"")).expect("valid");
            let files = p.files();
            let cargo = &files[0].1;
            assert!(cargo.contains("name = \"dfr_plugin_it\""), "{cargo}");
            assert!(cargo.contains(r#"path = "/path/to \"sdk\"""#), "{cargo}");
            assert!(cargo.contains("\n[workspace]\n"), "out of any workspace");
            let lib = &files[1].1;
            assert!(!lib.contains("{{"), "{kind}: every placeholder filled");
            assert!(lib.contains(&format!("kind: StageKind::{kind:?}")), "{kind}");
            assert!(lib.contains("name: \"it\".into()") && lib.contains("export_plugin!(It)"));
            assert!(lib.contains("#[test]"), "one unit test");
        }
    }

    #[test]
    fn a_non_empty_folder_is_refused() {
        let dir = std::env::temp_dir().join(format!("dfr-template-{}", std::process::id()));
        let p = NewPlugin::new("it", StageKind::Filter, Path::new("/sdk")).expect("valid");
        let written = p.write(&dir).expect("writes");
        assert_eq!(written.len(), 3);
        assert!(matches!(p.write(&dir), Err(TemplateError::Exists(_))));
        std::fs::remove_dir_all(&dir).expect("clean up");
    }
}
