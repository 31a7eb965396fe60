//! The check every command runs on a path the user gives it to write (`--out`, `--model`,
//! `--report`), before it does any work: a wrong path costs nothing, and no output flag can
//! overwrite the workspace's own files.
//!
//! A file to write is refused when
//! - it lies inside the workspace folder (the catalog, `datasets/`, `runs/`, `plugins/`, anything
//!   under it), judged after resolving relative paths, `.`, `..` and every symbolic link of the
//!   path and of the workspace's path, so that `link/catalog.sqlite` with `link → ws` is caught;
//! - its extension does not name the format the command writes;
//! - its folder does not exist, is not a folder, or is not writable (said which);
//! - it exists and `--force` was not given; with `--force` it is replaced atomically (the
//!   writers use [`dfr_core::atomic::AtomicFile`]). A folder, or something that is not a
//!   regular file (a device, a pipe), is refused even with `--force`: renaming a file over
//!   `/dev/null` would replace the device.
//!
//! A folder to write (`experiment --report`, `demo --out`) keeps its command's own rules about
//! what may already be there; this check adds that it must lie outside the workspace and must
//! not hold the workspace (a demo folder is replaced whole).

use std::collections::VecDeque;
use std::ffi::OsString;
use std::io;
use std::path::{Component, Path, PathBuf};

use crate::TableFormat;
use crate::error::{OutputPathError, OutputProblem};

/// Symbolic links followed while resolving one path before giving up (Linux's own limit).
const MAX_LINKS: usize = 40;

/// What a command writes to a user's file, which fixes the extensions it may have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputFormat {
    /// A table: `.csv` or `.parquet` (as [`TableFormat::from_path`] reads the extension).
    Table,
    /// A long CSV of recordings (`simulate mira --out`): `.csv`.
    LongCsv,
    /// A saved model: `.json`.
    Model,
    /// A figure: `.svg` or `.png`.
    Figure,
}

impl OutputFormat {
    /// Whether `path`'s extension is one this format is written with.
    pub fn accepts(self, path: &Path) -> bool {
        let extension = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        match self {
            OutputFormat::Table => TableFormat::from_path(path).is_some(),
            OutputFormat::LongCsv => extension.as_deref() == Some("csv"),
            OutputFormat::Model => extension.as_deref() == Some("json"),
            OutputFormat::Figure => matches!(extension.as_deref(), Some("svg" | "png")),
        }
    }

    /// The extensions, as an error message lists them.
    pub fn extensions(self) -> &'static str {
        match self {
            OutputFormat::Table => ".csv or .parquet",
            OutputFormat::LongCsv => ".csv",
            OutputFormat::Model => ".json",
            OutputFormat::Figure => ".svg or .png",
        }
    }
}

/// Checks that `path` may be written as a file of `format` by a command working on the
/// workspace folder `workspace` (relative paths taken from the current folder). `force` allows
/// replacing an existing file. Nothing is written.
pub fn check_output_file(
    path: &Path,
    format: OutputFormat,
    workspace: &Path,
    force: bool,
) -> Result<(), OutputPathError> {
    let cwd = current_dir(path)?;
    check_file_from(&cwd, path, format, workspace, force)
}

/// Checks that `path` may be written as an output folder of a command working on `workspace`:
/// it is neither inside the workspace nor holds it, and is not a file. What may already be in
/// the folder is the command's own rule. Nothing is written.
pub fn check_output_folder(path: &Path, workspace: &Path) -> Result<(), OutputPathError> {
    let cwd = current_dir(path)?;
    check_folder_from(&cwd, path, workspace)
}

fn current_dir(path: &Path) -> Result<PathBuf, OutputPathError> {
    std::env::current_dir().map_err(|source| OutputPathError {
        path: path.to_path_buf(),
        problem: OutputProblem::Unresolvable { source },
    })
}

/// [`check_output_file`] with relative paths taken from `cwd`.
fn check_file_from(
    cwd: &Path,
    path: &Path,
    format: OutputFormat,
    workspace: &Path,
    force: bool,
) -> Result<(), OutputPathError> {
    let refuse = |problem| OutputPathError { path: path.to_path_buf(), problem };
    let resolved =
        resolve(cwd, path).map_err(|source| refuse(OutputProblem::Unresolvable { source }))?;
    let ws =
        resolve(cwd, workspace).map_err(|source| refuse(OutputProblem::Unresolvable { source }))?;
    if resolved.starts_with(&ws) {
        return Err(refuse(inside(cwd, path, workspace, &resolved)));
    }
    if path.file_name().is_none() {
        return Err(refuse(OutputProblem::NoFileName));
    }
    if !format.accepts(path) {
        return Err(refuse(OutputProblem::WrongExtension { expected: format.extensions() }));
    }
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => cwd.join(p),
        _ => cwd.to_path_buf(),
    };
    let shown = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    check_writable_folder(&folder, shown).map_err(refuse)?;
    let absolute = cwd.join(path);
    if std::fs::symlink_metadata(&absolute).is_ok() {
        match std::fs::metadata(&absolute) {
            Ok(m) if m.is_dir() => return Err(refuse(OutputProblem::IsAFolder)),
            Ok(m) if !m.is_file() => return Err(refuse(OutputProblem::NotARegularFile)),
            // A regular file, or a link to nothing: replaced only when asked.
            _ if !force => return Err(refuse(OutputProblem::Exists)),
            _ => {}
        }
    }
    Ok(())
}

/// [`check_output_folder`] with relative paths taken from `cwd`.
fn check_folder_from(cwd: &Path, path: &Path, workspace: &Path) -> Result<(), OutputPathError> {
    let refuse = |problem| OutputPathError { path: path.to_path_buf(), problem };
    let resolved =
        resolve(cwd, path).map_err(|source| refuse(OutputProblem::Unresolvable { source }))?;
    let ws =
        resolve(cwd, workspace).map_err(|source| refuse(OutputProblem::Unresolvable { source }))?;
    if resolved.starts_with(&ws) {
        return Err(refuse(inside(cwd, path, workspace, &resolved)));
    }
    if ws.starts_with(&resolved) {
        return Err(refuse(OutputProblem::HoldsWorkspace { workspace: workspace.to_path_buf() }));
    }
    if std::fs::metadata(cwd.join(path)).is_ok_and(|m| !m.is_dir()) {
        return Err(refuse(OutputProblem::NotAFolder));
    }
    Ok(())
}

/// The refusal of a path inside the workspace, with where it leads when that is not plain from
/// the path as given.
fn inside(cwd: &Path, path: &Path, workspace: &Path, resolved: &Path) -> OutputProblem {
    let plain = lexical(cwd, path).starts_with(lexical(cwd, workspace));
    OutputProblem::InsideWorkspace {
        workspace: workspace.to_path_buf(),
        resolved: (!plain).then(|| resolved.to_path_buf()),
    }
}

/// Checks that `folder` (shown as `shown`) exists, is a folder, and that a file can be created
/// in it: an unnamed temporary file is made and dropped (`O_TMPFILE`, so nothing appears), which
/// answers for permissions, ACLs and read-only mounts alike.
fn check_writable_folder(folder: &Path, shown: &Path) -> Result<(), OutputProblem> {
    let folder_named = || shown.to_path_buf();
    match std::fs::metadata(folder) {
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            return Err(OutputProblem::MissingFolder { folder: folder_named() });
        }
        Err(e) => {
            return Err(OutputProblem::FolderNotWritable { folder: folder_named(), source: e });
        }
        Ok(m) if !m.is_dir() => {
            return Err(OutputProblem::ParentNotAFolder { folder: folder_named() });
        }
        Ok(_) => {}
    }
    tempfile::tempfile_in(folder)
        .map(drop)
        .map_err(|source| OutputProblem::FolderNotWritable { folder: folder_named(), source })
}

/// `path` made absolute from `cwd`, with `.` and `..` applied and every symbolic link replaced
/// by what it points to, as the kernel would walk it. Unlike [`std::fs::canonicalize`], the
/// path need not exist: from the first missing component on, the rest is applied as written,
/// and a link that points nowhere is still followed (its target may be inside the workspace).
fn resolve(cwd: &Path, path: &Path) -> io::Result<PathBuf> {
    let mut pending: VecDeque<OsString> = VecDeque::new();
    let absolute = cwd.join(path);
    push_front(&mut pending, &absolute);
    let mut resolved = PathBuf::from("/");
    let mut links = 0usize;
    while let Some(part) = pending.pop_front() {
        match part.to_str() {
            Some("/") => resolved = PathBuf::from("/"),
            Some(".") => {}
            Some("..") => {
                resolved.pop();
            }
            _ => {
                let candidate = resolved.join(&part);
                let is_link =
                    std::fs::symlink_metadata(&candidate).is_ok_and(|m| m.file_type().is_symlink());
                if is_link {
                    links += 1;
                    if links > MAX_LINKS {
                        return Err(io::Error::other(format!(
                            "more than {MAX_LINKS} symbolic links on the way (a loop?)"
                        )));
                    }
                    let target = std::fs::read_link(&candidate)?;
                    // A relative target is taken from the link's folder, which `resolved` is.
                    push_front(&mut pending, &target);
                } else {
                    resolved = candidate;
                }
            }
        }
    }
    Ok(resolved)
}

/// `path` made absolute from `cwd` with `.` and `..` applied as written, links not followed:
/// where the path points to the eye, to tell whether a refusal must say where it really leads.
fn lexical(cwd: &Path, path: &Path) -> PathBuf {
    let mut out = PathBuf::from("/");
    for c in cwd.join(path).components() {
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::Normal(name) => out.push(name),
            Component::RootDir | Component::CurDir | Component::Prefix(_) => {}
        }
    }
    out
}

/// Puts `path`'s components in front of `pending`, a root as `/`, `.` and `..` as themselves.
fn push_front(pending: &mut VecDeque<OsString>, path: &Path) {
    let parts: Vec<OsString> = path
        .components()
        .filter_map(|c| match c {
            Component::RootDir => Some(OsString::from("/")),
            Component::CurDir => Some(OsString::from(".")),
            Component::ParentDir => Some(OsString::from("..")),
            Component::Normal(name) => Some(name.to_os_string()),
            Component::Prefix(_) => None,
        })
        .collect();
    for part in parts.into_iter().rev() {
        pending.push_front(part);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A temporary folder with a workspace `ws` holding a catalog and a dataset file.
    fn setup() -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().expect("dir");
        let root = dir.path().canonicalize().expect("canonical");
        std::fs::create_dir_all(root.join("ws/datasets")).expect("ws");
        std::fs::write(root.join("ws/catalog.sqlite"), b"catalog").expect("catalog");
        std::fs::write(root.join("ws/datasets/a.parquet"), b"data").expect("dataset");
        (dir, root)
    }

    fn problem(result: Result<(), OutputPathError>) -> OutputProblem {
        result.expect_err("refused").problem
    }

    fn is_inside(p: &OutputProblem) -> bool {
        matches!(p, OutputProblem::InsideWorkspace { .. })
    }

    #[test]
    fn resolving_applies_dot_dot_and_relative_paths() {
        let (_dir, root) = setup();
        assert_eq!(
            resolve(&root, Path::new("ws/./x/../catalog.sqlite")).expect("r"),
            root.join("ws/catalog.sqlite")
        );
        assert_eq!(
            resolve(&root.join("ws"), Path::new("../out.csv")).expect("r"),
            root.join("out.csv")
        );
        assert_eq!(
            resolve(&root, Path::new("missing/deeper/../f")).expect("r"),
            root.join("missing/f")
        );
        assert_eq!(resolve(&root, Path::new("/")).expect("r"), PathBuf::from("/"));
    }

    #[cfg(unix)]
    #[test]
    fn resolving_follows_links_even_dangling_ones() {
        let (_dir, root) = setup();
        std::os::unix::fs::symlink(root.join("ws"), root.join("link")).expect("link");
        std::os::unix::fs::symlink("ws/datasets", root.join("rel")).expect("relative link");
        std::os::unix::fs::symlink("ws/nothing-yet.csv", root.join("dangling")).expect("dangling");
        std::os::unix::fs::symlink("loop", root.join("loop")).expect("loop");
        assert_eq!(
            resolve(&root, Path::new("link/catalog.sqlite")).expect("r"),
            root.join("ws/catalog.sqlite")
        );
        assert_eq!(
            resolve(&root, Path::new("rel/../catalog.sqlite")).expect("r"),
            root.join("ws/catalog.sqlite"),
            "`..` after a link leaves the link's target"
        );
        assert_eq!(
            resolve(&root, Path::new("dangling")).expect("r"),
            root.join("ws/nothing-yet.csv")
        );
        assert!(resolve(&root, Path::new("loop/x")).is_err(), "a loop is an error, not a hang");
    }

    #[test]
    fn the_workspace_and_anything_under_it_are_refused() {
        let (_dir, root) = setup();
        let ws = root.join("ws");
        for path in [
            "ws/catalog.sqlite",
            "ws/datasets/a.parquet",
            "ws/runs/1/new.csv",
            "ws/x/../out.csv",
            "out/../ws/out.csv",
        ] {
            let p =
                problem(check_file_from(&root, Path::new(path), OutputFormat::Table, &ws, true));
            assert!(is_inside(&p), "{path}: {p}");
        }
        // The workspace given relatively, or from another folder with `..`.
        let p = problem(check_file_from(
            &root.join("ws/datasets"),
            Path::new("a.parquet"),
            OutputFormat::Table,
            Path::new(".."),
            true,
        ));
        assert!(is_inside(&p), "{p}");
        // Outside it, next to it, or under a name that starts like it, is fine.
        assert!(
            check_file_from(&root, Path::new("ws2.csv"), OutputFormat::Table, &ws, false).is_ok()
        );
        std::fs::create_dir(root.join("wsx")).expect("wsx");
        assert!(
            check_file_from(
                &root,
                Path::new("wsx/out.csv"),
                OutputFormat::Table,
                Path::new("ws"),
                false
            )
            .is_ok()
        );
    }

    #[cfg(unix)]
    #[test]
    fn links_into_the_workspace_are_refused_from_either_side() {
        let (_dir, root) = setup();
        std::os::unix::fs::symlink(root.join("ws"), root.join("link")).expect("link");
        std::os::unix::fs::symlink(root.join("ws/catalog.sqlite"), root.join("catalog.csv"))
            .expect("file link");
        let ws = root.join("ws");
        for path in ["link/catalog.sqlite", "link/datasets/new.csv", "catalog.csv"] {
            let p =
                problem(check_file_from(&root, Path::new(path), OutputFormat::Table, &ws, true));
            assert!(is_inside(&p), "{path}: {p}");
            assert!(
                p.to_string().contains(&*root.join("ws").to_string_lossy()),
                "says where it leads: {p}"
            );
        }
        // The workspace reached through the link.
        let p = problem(check_file_from(
            &root,
            Path::new("ws/catalog.sqlite"),
            OutputFormat::Table,
            Path::new("link"),
            true,
        ));
        assert!(is_inside(&p), "{p}");
    }

    #[test]
    fn each_format_takes_its_extensions() {
        let (_dir, root) = setup();
        let ws = root.join("ws");
        let cases = [
            ("t.csv", OutputFormat::Table, true),
            ("t.PARQUET", OutputFormat::Table, true),
            ("t.json", OutputFormat::Table, false),
            ("r.csv", OutputFormat::LongCsv, true),
            ("r.parquet", OutputFormat::LongCsv, false),
            ("m.json", OutputFormat::Model, true),
            ("m.sqlite", OutputFormat::Model, false),
            ("f.svg", OutputFormat::Figure, true),
            ("f.png", OutputFormat::Figure, true),
            ("f.jpg", OutputFormat::Figure, false),
            ("noextension", OutputFormat::Model, false),
        ];
        for (name, format, ok) in cases {
            let result = check_file_from(&root, Path::new(name), format, &ws, false);
            assert_eq!(result.is_ok(), ok, "{name} as {format:?}: {result:?}");
            if !ok {
                let p = problem(result);
                assert!(p.to_string().contains(format.extensions()), "{p}");
            }
        }
    }

    #[test]
    fn an_existing_file_needs_force_and_a_folder_never_passes() {
        let (_dir, root) = setup();
        let ws = root.join("ws");
        std::fs::write(root.join("old.csv"), b"x").expect("old");
        let p =
            problem(check_file_from(&root, Path::new("old.csv"), OutputFormat::Table, &ws, false));
        assert!(matches!(p, OutputProblem::Exists), "{p}");
        assert!(p.to_string().contains("--force"), "{p}");
        assert!(
            check_file_from(&root, Path::new("old.csv"), OutputFormat::Table, &ws, true).is_ok()
        );
        std::fs::create_dir(root.join("dir.csv")).expect("dir");
        let p =
            problem(check_file_from(&root, Path::new("dir.csv"), OutputFormat::Table, &ws, true));
        assert!(matches!(p, OutputProblem::IsAFolder), "{p}");
        let p = problem(check_file_from(
            &root,
            Path::new("/dev/null.csv/.."),
            OutputFormat::Table,
            &ws,
            true,
        ));
        assert!(matches!(p, OutputProblem::NoFileName), "{p}");
    }

    #[cfg(unix)]
    #[test]
    fn a_device_is_refused_even_with_force() {
        let (_dir, root) = setup();
        std::os::unix::fs::symlink("/dev/null", root.join("null.csv")).expect("link");
        let p = problem(check_file_from(
            &root,
            Path::new("null.csv"),
            OutputFormat::Table,
            &root.join("ws"),
            true,
        ));
        assert!(matches!(p, OutputProblem::NotARegularFile), "{p}");
    }

    #[test]
    fn the_folder_must_exist_be_a_folder_and_be_writable() {
        let (_dir, root) = setup();
        let ws = root.join("ws");
        let p = problem(check_file_from(
            &root,
            Path::new("nowhere/out.csv"),
            OutputFormat::Table,
            &ws,
            false,
        ));
        assert!(
            matches!(&p, OutputProblem::MissingFolder { folder } if folder == Path::new("nowhere")),
            "{p}"
        );
        assert!(p.to_string().contains("nowhere does not exist"), "{p}");
        std::fs::write(root.join("file"), b"x").expect("file");
        let p = problem(check_file_from(
            &root,
            Path::new("file/out.csv"),
            OutputFormat::Table,
            &ws,
            false,
        ));
        assert!(matches!(p, OutputProblem::ParentNotAFolder { .. }), "{p}");
        #[cfg(target_os = "linux")]
        {
            let p = problem(check_file_from(
                &root,
                Path::new("/proc/out.csv"),
                OutputFormat::Table,
                &ws,
                false,
            ));
            assert!(matches!(p, OutputProblem::FolderNotWritable { .. }), "{p}");
            assert!(p.to_string().contains("/proc is not writable"), "{p}");
        }
    }

    #[test]
    fn a_folder_is_refused_inside_the_workspace_or_around_it() {
        let (_dir, root) = setup();
        let ws = root.join("ws");
        let p = problem(check_folder_from(&root, Path::new("ws/report"), &ws));
        assert!(is_inside(&p), "{p}");
        let p = problem(check_folder_from(&root, Path::new("."), &ws));
        assert!(matches!(p, OutputProblem::HoldsWorkspace { .. }), "{p}");
        let p = problem(check_folder_from(&root, Path::new("ws/catalog.sqlite"), &ws));
        assert!(is_inside(&p), "{p}");
        std::fs::write(root.join("plain"), b"x").expect("file");
        let p = problem(check_folder_from(&root, Path::new("plain"), &ws));
        assert!(matches!(p, OutputProblem::NotAFolder), "{p}");
        assert!(check_folder_from(&root, Path::new("report"), &ws).is_ok());
        assert!(
            check_folder_from(&root, Path::new("new/deeper/report"), &ws).is_ok(),
            "the command creates it"
        );
    }
}
