//! Finding plugins: `--plugin-dir` folders, then `DFR_PLUGIN_PATH`, then the workspace's
//! `plugins/` folder, then the folder of the `dfr` executable — never the current directory
//! implicitly. The first plugin found with a name wins; later ones are reported as shadowed.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use dfr_plugin_sdk::LIBRARY_PREFIX;

use super::{HostError, PluginLibrary};

/// Where a search folder came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchOrigin {
    /// `--plugin-dir`.
    Flag,
    /// `DFR_PLUGIN_PATH`.
    Environment,
    /// The workspace's `plugins/` folder.
    Workspace,
    /// The folder of the `dfr` executable (where `cargo build` puts the stock plugins).
    Executable,
}

impl SearchOrigin {
    /// How `dfr plugins` names it.
    pub fn name(self) -> &'static str {
        match self {
            SearchOrigin::Flag => "--plugin-dir",
            SearchOrigin::Environment => "DFR_PLUGIN_PATH",
            SearchOrigin::Workspace => "workspace",
            SearchOrigin::Executable => "executable",
        }
    }
}

/// One folder of the search path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SearchDir {
    /// The folder.
    pub dir: PathBuf,
    /// Where it came from.
    pub origin: SearchOrigin,
}

/// The search path, in order. Relative folders are taken as given (the user named them);
/// nothing is added for the current directory.
pub fn search_path(
    flags: &[PathBuf],
    env: Option<OsString>,
    workspace: Option<&Path>,
    executable_dir: Option<PathBuf>,
) -> Vec<SearchDir> {
    let mut dirs: Vec<SearchDir> =
        flags.iter().map(|d| SearchDir { dir: d.clone(), origin: SearchOrigin::Flag }).collect();
    if let Some(env) = env {
        dirs.extend(
            std::env::split_paths(&env)
                .filter(|p| !p.as_os_str().is_empty())
                .map(|dir| SearchDir { dir, origin: SearchOrigin::Environment }),
        );
    }
    if let Some(ws) = workspace {
        dirs.push(SearchDir { dir: ws.join("plugins"), origin: SearchOrigin::Workspace });
    }
    if let Some(dir) = executable_dir {
        dirs.push(SearchDir { dir, origin: SearchOrigin::Executable });
    }
    dirs
}

/// Whether a file name is a plugin library's: `<lib>dfr_plugin_<name>.<so|dylib|dll>`.
pub fn is_plugin_file(path: &Path) -> bool {
    let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
        return false;
    };
    let prefix = format!("{}{LIBRARY_PREFIX}", std::env::consts::DLL_PREFIX);
    name.starts_with(&prefix) && name.ends_with(std::env::consts::DLL_SUFFIX)
}

/// A plugin found on the search path.
#[derive(Debug, Clone)]
pub struct FoundPlugin {
    /// The loaded library.
    pub library: Arc<PluginLibrary>,
    /// Where its folder came from.
    pub origin: SearchOrigin,
}

/// A plugin hidden by an earlier one of the same name.
#[derive(Debug, Clone)]
pub struct ShadowedPlugin {
    /// Its name.
    pub name: String,
    /// Its file.
    pub path: PathBuf,
    /// The file of the plugin that wins.
    pub by: PathBuf,
}

/// Everything the search found.
#[derive(Debug, Default)]
pub struct Discovery {
    /// The plugins that win, in search order.
    pub plugins: Vec<FoundPlugin>,
    /// Plugins shadowed by an earlier one of the same name.
    pub shadowed: Vec<ShadowedPlugin>,
    /// Files that look like plugins but could not be loaded, with why.
    pub refused: Vec<HostError>,
}

impl Discovery {
    /// Searches `dirs` in order; missing folders are skipped.
    pub fn search(dirs: &[SearchDir]) -> Discovery {
        let mut found = Discovery::default();
        for dir in dirs {
            let Ok(entries) = std::fs::read_dir(&dir.dir) else { continue };
            let mut files: Vec<PathBuf> = entries
                .filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| p.is_file() && is_plugin_file(p))
                .collect();
            files.sort();
            for file in files {
                match PluginLibrary::load(&file) {
                    Ok(library) => found.add(library, dir.origin),
                    Err(e) => found.refused.push(e),
                }
            }
        }
        found
    }

    fn add(&mut self, library: Arc<PluginLibrary>, origin: SearchOrigin) {
        let name = &library.metadata().name;
        if let Some(winner) = self.plugins.iter().find(|p| &p.library.metadata().name == name) {
            if winner.library.path() != library.path() {
                self.shadowed.push(ShadowedPlugin {
                    name: name.clone(),
                    path: library.path().to_path_buf(),
                    by: winner.library.path().to_path_buf(),
                });
            }
            return;
        }
        self.plugins.push(FoundPlugin { library, origin });
    }

    /// The plugin named `name`.
    pub fn get(&self, name: &str) -> Result<Arc<PluginLibrary>, HostError> {
        self.plugins
            .iter()
            .find(|p| p.library.metadata().name == name)
            .map(|p| p.library.clone())
            .ok_or_else(|| {
                let known: Vec<&str> =
                    self.plugins.iter().map(|p| p.library.metadata().name.as_str()).collect();
                HostError::UnknownPlugin {
                    name: name.to_string(),
                    known: if known.is_empty() { "none found".into() } else { known.join(", ") },
                }
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn search_path_has_the_documented_order_and_no_current_directory() {
        let env = std::env::join_paths([Path::new("/e1"), Path::new("/e2")]).expect("joins");
        let dirs = search_path(
            &[PathBuf::from("/flag")],
            Some(env),
            Some(Path::new("/ws")),
            Some(PathBuf::from("/bin")),
        );
        let got: Vec<(&str, SearchOrigin)> =
            dirs.iter().map(|d| (d.dir.to_str().unwrap_or(""), d.origin)).collect();
        assert_eq!(
            got,
            [
                ("/flag", SearchOrigin::Flag),
                ("/e1", SearchOrigin::Environment),
                ("/e2", SearchOrigin::Environment),
                ("/ws/plugins", SearchOrigin::Workspace),
                ("/bin", SearchOrigin::Executable),
            ]
        );
        assert!(!dirs.iter().any(|d| d.dir == Path::new(".")));
    }

    #[test]
    fn plugin_files_are_recognised_by_name() {
        let ok =
            format!("{}dfr_plugin_x{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX);
        assert!(is_plugin_file(Path::new(&ok)));
        assert!(!is_plugin_file(Path::new("libother.so")));
        assert!(!is_plugin_file(Path::new("dfr_plugin_x.txt")));
    }
}
