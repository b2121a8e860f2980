//! Outputs that appear only when complete. A command writes its folder `OUT` into a fresh
//! sibling `OUT.partial-PID` and renames it to `OUT` once everything is written, so that an
//! error or an interruption (Ctrl-C) leaves the partial folder, named so, and never a folder
//! `OUT` that looks complete. A non-empty `OUT` is refused unless `--force`, which replaces it:
//! the old folder is removed just before the rename, so no old file survives beside the new.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};

/// Write the folder `out` with `write`, which gets the staging folder to write into; `force`
/// replaces a non-empty `out`. On an error the staging folder is kept if `write` put anything
/// in it (the error says where), removed otherwise.
pub fn staged<T>(out: &Path, force: bool, write: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
    let staging = begin(out, force)?;
    match write(&staging) {
        Ok(value) => {
            commit(&staging, out, force)?;
            Ok(value)
        }
        Err(error) if is_empty_folder(&staging) => {
            // Nothing written: no trace of the attempt.
            let _ = fs::remove_dir(&staging);
            Err(error)
        }
        Err(error) => Err(anyhow!("{error:#}\n(the incomplete outputs are in {})", staging.display())),
    }
}

/// Write the file `out` with `write`, which gets a sibling `OUT.partial-PID` to write into,
/// renamed to `out` (replacing it) once `write` succeeds; an error removes the partial file.
pub fn staged_file<T>(out: &Path, write: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
    let staging = partial_path(out)?;
    match write(&staging) {
        Ok(value) => {
            fs::rename(&staging, out)
                .with_context(|| format!("cannot move {} to {}", staging.display(), out.display()))?;
            Ok(value)
        }
        Err(error) => {
            let _ = fs::remove_file(&staging);
            Err(error)
        }
    }
}

/// `OUT.partial-PID` beside `out`.
fn partial_path(out: &Path) -> Result<PathBuf> {
    let Some(name) = out.file_name() else {
        bail!("--out {}: name a folder or file, not '.', '..' or a root", out.display());
    };
    Ok(out.with_file_name(format!("{}.partial-{}", name.to_string_lossy(), std::process::id())))
}

/// Refuse a non-empty `out` without `force` (and, with it, an `out` that holds the working
/// folder), and make a fresh, empty staging folder beside it.
fn begin(out: &Path, force: bool) -> Result<PathBuf> {
    let staging = partial_path(out)?;
    if out.exists() || out.is_symlink() {
        if !force && !is_empty_folder(out) {
            let what = if out.is_dir() { "is a folder that is not empty" } else { "exists and is no folder" };
            bail!(
                "--out {} {what}; pass --force to replace it (everything in it is removed), or choose another",
                out.display()
            );
        }
        if force && std::env::current_dir().is_ok_and(|here| holds(out, &here)) {
            bail!("--out {} holds the working folder; --force will not remove it", out.display());
        }
    }
    if let Some(parent) = staging.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
    }
    if staging.exists() {
        // Left by an earlier process that had the same id.
        fs::remove_dir_all(&staging).with_context(|| format!("cannot remove the stale {}", staging.display()))?;
    }
    fs::create_dir(&staging).with_context(|| format!("cannot create {}", staging.display()))?;
    Ok(staging)
}

/// Whether the folder `out` is `here` or holds it.
fn holds(out: &Path, here: &Path) -> bool {
    match (out.canonicalize(), here.canonicalize()) {
        (Ok(out), Ok(here)) => here.starts_with(out),
        _ => false,
    }
}

/// Put the complete `staging` folder in place of `out`: an empty `out` (or, with `force`, any)
/// is removed first.
fn commit(staging: &Path, out: &Path, force: bool) -> Result<()> {
    if out.exists() || out.is_symlink() {
        if !force && !is_empty_folder(out) {
            bail!(
                "--out {} was filled while this command ran; the outputs are in {}",
                out.display(),
                staging.display()
            );
        }
        let removed = if out.is_dir() && !out.is_symlink() { fs::remove_dir_all(out) } else { fs::remove_file(out) };
        removed.with_context(|| format!("cannot remove the old {}", out.display()))?;
    }
    fs::rename(staging, out).with_context(|| format!("cannot move {} to {}", staging.display(), out.display()))
}

/// Whether `path` is a folder with nothing in it.
fn is_empty_folder(path: &Path) -> bool {
    fs::read_dir(path).is_ok_and(|mut entries| entries.next().is_none())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh folder for one test.
    fn scratch(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("fluidmas-staging-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn names(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> =
            fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        names.sort();
        names
    }

    #[test]
    fn a_complete_write_appears_under_its_name_and_nothing_else_remains() {
        let dir = scratch("ok");
        let out = dir.join("run");
        let seen = staged(&out, false, |staging| {
            assert!(staging.file_name().unwrap().to_string_lossy().starts_with("run.partial-"));
            assert!(!out.exists(), "the folder appears only at the end");
            fs::write(staging.join("summary.json"), "{}")?;
            Ok(7)
        })
        .unwrap();
        assert_eq!(seen, 7);
        assert_eq!(names(&dir), ["run"]);
        assert_eq!(names(&out), ["summary.json"]);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_non_empty_folder_is_refused_without_force_and_replaced_with_it() {
        let dir = scratch("force");
        let out = dir.join("run");
        fs::create_dir_all(&out).unwrap();
        fs::write(out.join("negotiation.csv"), "old").unwrap();
        let err = staged(&out, false, |_| Ok(())).unwrap_err().to_string();
        assert!(err.contains("--force") && err.contains("not empty"), "{err}");
        assert_eq!(names(&dir), ["run"], "no staging folder is left by a refusal");
        assert_eq!(names(&out), ["negotiation.csv"], "the old folder is untouched");

        staged(&out, true, |staging| Ok(fs::write(staging.join("summary.json"), "{}")?)).unwrap();
        assert_eq!(names(&out), ["summary.json"], "no old file survives");
        assert_eq!(names(&dir), ["run"]);

        fs::remove_dir_all(&out).unwrap();
        fs::create_dir(&out).unwrap();
        staged(&out, false, |staging| Ok(fs::write(staging.join("summary.json"), "{}")?)).unwrap();
        assert_eq!(names(&out), ["summary.json"], "an empty folder needs no --force");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_failed_write_leaves_its_partial_folder_and_no_out() {
        let dir = scratch("fail");
        let out = dir.join("report");
        let err = staged(&out, false, |staging| -> Result<()> {
            fs::write(staging.join("results.json"), "{}")?;
            bail!("run 'mpc' failed")
        })
        .unwrap_err()
        .to_string();
        assert!(!out.exists(), "no folder that looks complete");
        let partial = format!("report.partial-{}", std::process::id());
        assert_eq!(names(&dir), std::slice::from_ref(&partial));
        assert!(err.contains("run 'mpc' failed") && err.contains(&partial), "{err}");

        let err = staged(&dir.join("empty"), false, |_| -> Result<()> { bail!("bad input") }).unwrap_err();
        assert_eq!(err.to_string(), "bad input");
        assert_eq!(names(&dir), [partial], "an attempt that wrote nothing leaves nothing");

        let file = dir.join("series.csv");
        assert!(
            staged_file(&file, |p| -> Result<()> {
                fs::write(p, "half")?;
                bail!("stopped")
            })
            .is_err()
        );
        assert!(!file.exists() && names(&dir).len() == 1, "{:?}", names(&dir));
        staged_file(&file, |p| Ok(fs::write(p, "whole")?)).unwrap();
        assert_eq!(fs::read_to_string(&file).unwrap(), "whole");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn force_never_removes_the_working_folder_or_a_path_without_a_name() {
        let dir = scratch("here");
        let inner = dir.join("a/b");
        fs::create_dir_all(&inner).unwrap();
        assert!(holds(&dir, &inner) && holds(&inner, &inner) && holds(&dir.join("a/../a"), &inner));
        assert!(!holds(&dir.join("a/b/c"), &inner) && !holds(&dir.join("x"), &inner));
        let err = staged(Path::new(".."), true, |_| Ok(())).unwrap_err().to_string();
        assert!(err.contains("name a folder"), "{err}");
        fs::remove_dir_all(&dir).unwrap();
    }
}
