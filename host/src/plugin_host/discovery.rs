//! Finding plugins: `--plugin-dir` folders, then `DFR_PLUGIN_PATH`, then the workspace's
//! `plugins/` folder, then the folder of the `dfr` executable — never the current directory
//! implicitly. The first plugin found with a name wins; later ones are reported as shadowed.

use std::collections::HashSet;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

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

/// A file in a plugin folder that was not loaded, with why.
#[derive(Debug)]
pub struct RefusedPlugin {
    /// The plugin name its file name gives (`libdfr_plugin_<name>.so`, or `x` for `x.so`).
    pub name: String,
    /// Why (names the file).
    pub error: HostError,
}

impl RefusedPlugin {
    /// The refused file.
    pub fn path(&self) -> Option<&Path> {
        self.error.path()
    }
}

impl std::fmt::Display for RefusedPlugin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.error.fmt(f)
    }
}

/// Everything the search found.
#[derive(Debug, Default)]
pub struct Discovery {
    /// The plugins that win, in search order.
    pub plugins: Vec<FoundPlugin>,
    /// Plugins shadowed by an earlier one of the same name.
    pub shadowed: Vec<ShadowedPlugin>,
    /// Files that look like plugins but could not be loaded, and wrongly named libraries in
    /// the folders the user gave, with why.
    pub refused: Vec<RefusedPlugin>,
    /// The names whose shadowing has been warned about by [`Discovery::get`] (once each).
    warned: Mutex<HashSet<String>>,
}

/// The plugin name a file's name gives: `libdfr_plugin_<name>.so` → `<name>`, and for a
/// wrongly named library the name it was likely meant to have (`x.so`, `dfr_plugin_x.so`).
pub fn plugin_name_of(path: &Path) -> String {
    let file = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let file = file.strip_suffix(std::env::consts::DLL_SUFFIX).unwrap_or(&file);
    let file = file.strip_prefix(std::env::consts::DLL_PREFIX).unwrap_or(file);
    file.strip_prefix(LIBRARY_PREFIX).unwrap_or(file).to_string()
}

/// Whether a file that is not named as a plugin looks meant as one: a shared library by its
/// extension, or a name holding `dfr_plugin`.
fn looks_meant_as_plugin(path: &Path) -> bool {
    path.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
        n.ends_with(std::env::consts::DLL_SUFFIX)
            || n.contains(LIBRARY_PREFIX.trim_end_matches('_'))
    })
}

/// Whether a file starts like a shared library (ELF, Mach-O or PE).
fn is_shared_library(path: &Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 4];
    let read = std::fs::File::open(path).and_then(|mut f| f.read_exact(&mut head));
    read.is_ok()
        && (head == *b"\x7fELF"
            || matches!(head, [0xcf | 0xce, 0xfa, 0xed, 0xfe] | [0xca, 0xfe, 0xba, 0xbe])
            || head[..2] == *b"MZ")
}

/// Why a file that looks meant as a plugin is not loaded.
fn misnamed(path: &Path) -> RefusedPlugin {
    let name = plugin_name_of(path);
    let wanted = format!(
        "{}{LIBRARY_PREFIX}{name}{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    );
    let what = if is_shared_library(path) {
        "a shared library not named as a plugin"
    } else {
        "not a shared library, and not named as a plugin"
    };
    RefusedPlugin {
        error: HostError::Misnamed {
            path: path.to_path_buf(),
            reason: format!("{what} (a plugin's file is named {wanted}); it was not loaded"),
        },
        name,
    }
}

impl Discovery {
    /// Searches `dirs` in order; missing folders are skipped.
    pub fn search(dirs: &[SearchDir]) -> Discovery {
        let mut found = Discovery::default();
        for dir in dirs {
            let Ok(entries) = std::fs::read_dir(&dir.dir) else { continue };
            let mut files: Vec<PathBuf> =
                entries.filter_map(Result::ok).map(|e| e.path()).filter(|p| p.is_file()).collect();
            files.sort();
            for file in files {
                if !is_plugin_file(&file) {
                    // The executable's folder holds other files (and, in a build tree, other
                    // libraries): only the folders the user gave are held to plugin names.
                    if dir.origin != SearchOrigin::Executable && looks_meant_as_plugin(&file) {
                        found.refused.push(misnamed(&file));
                    }
                    continue;
                }
                match PluginLibrary::load(&file) {
                    Ok(library) => found.add(library, dir.origin),
                    Err(error) => {
                        found.refused.push(RefusedPlugin { name: plugin_name_of(&file), error })
                    }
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

    /// Logs, once per name, that the plugin used at `winner` hides other files of its name.
    fn warn_shadowing(&self, name: &str, winner: &Path) {
        let hidden: Vec<String> = self
            .shadowed
            .iter()
            .filter(|s| s.name == name)
            .map(|s| s.path.display().to_string())
            .collect();
        if hidden.is_empty() {
            return;
        }
        let mut warned = self.warned.lock().unwrap_or_else(|p| p.into_inner());
        if warned.insert(name.to_string()) {
            tracing::warn!(
                "plugin '{name}': using {}, which shadows {} (the first folder on the search \
                 path wins; `dfr plugins` lists them)",
                winner.display(),
                hidden.join(", ")
            );
        }
    }

    /// The plugin named `name`, for use: when it shadows others of that name, a warning naming
    /// its file and theirs is logged (once per name for this search, so once per command).
    /// When no plugin has the name but a file of that name was refused, the error says which
    /// file and why.
    pub fn get(&self, name: &str) -> Result<Arc<PluginLibrary>, HostError> {
        let found = self.plugins.iter().find(|p| p.library.metadata().name == name);
        if let Some(winner) = found {
            self.warn_shadowing(name, winner.library.path());
            return Ok(winner.library.clone());
        }
        if let Some(refused) = self.refused.iter().find(|r| r.name == name) {
            return Err(HostError::Refused {
                name: name.to_string(),
                path: refused.path().map(Path::to_path_buf).unwrap_or_default(),
                reason: refused.error.reason(),
            });
        }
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
