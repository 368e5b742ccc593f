//! File output that never leaves a half-written file: write to a temporary
//! file in the same directory, flush it to disk, then rename over the target.

use std::io::Write;
use std::path::{Path, PathBuf};

/// The root of every process's scratch directories, under the system's
/// temporary directory: `hugdrl-scratch.PID`.
const SCRATCH_PREFIX: &str = "hugdrl-scratch.";

/// Removes the scratch roots of processes that no longer run.
fn sweep_scratch() {
    let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) else { return };
    for e in entries.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = n.strip_prefix(SCRATCH_PREFIX).and_then(|p| p.parse::<u32>().ok()) else { continue };
        if pid != std::process::id() && !Path::new("/proc").join(pid.to_string()).exists() {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// An empty scratch directory `name` of this process
/// (`$TMPDIR/hugdrl-scratch.PID/name`), for tests and benchmarks. The first
/// call in a process removes the scratch roots of processes that are gone:
/// a fixture shared by a whole test binary (a `OnceLock`) is never dropped,
/// and a failed test's files stay for a look until the next run, but runs
/// do not pile up (a test suite used to leave some 40 directories, up to
/// 80 MB each, per run).
///
/// # Errors
/// Creating or emptying the directory.
pub fn scratch_dir(name: &str) -> std::io::Result<PathBuf> {
    static SWEPT: std::sync::Once = std::sync::Once::new();
    SWEPT.call_once(sweep_scratch);
    let dir = std::env::temp_dir().join(format!("{SCRATCH_PREFIX}{}", std::process::id())).join(name);
    match std::fs::remove_dir_all(&dir) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
        _ => {}
    }
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

/// Writes `bytes` to `path` atomically.
///
/// # Errors
/// Any I/O error, with the path in the message; the target is untouched then.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |f| f.write_all(bytes), |e| e)
        .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", path.display())))
}

/// Writes `path` atomically with what `write` writes into the temporary
/// file (a file too large to build in memory first, streamed).
///
/// # Errors
/// `write`'s error, or creating, syncing or renaming the temporary file
/// (through `io_error`); the target is untouched then.
pub fn write_atomic_with<E>(
    path: &Path,
    write: impl FnOnce(&mut std::fs::File) -> Result<(), E>,
    io_error: impl Fn(std::io::Error) -> E,
) -> Result<(), E> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(&io_error)?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp.{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(&io_error)?;
        write(&mut f)?;
        f.sync_all().map_err(&io_error)?;
        std::fs::rename(&tmp, path).map_err(&io_error)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Removes what interrupted [`write_atomic`]s left in `dir`: `.NAME.tmp.PID`
/// files of processes that no longer run (a `kill -9` mid-write). Returns
/// how many it removed; a missing directory has none.
///
/// # Errors
/// Listing the directory or removing a file.
pub fn remove_stale_temporaries(dir: &Path) -> std::io::Result<usize> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(e),
    };
    let mut removed = 0;
    for entry in entries {
        let entry = entry?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(pid) =
            name.strip_prefix('.').and_then(|n| n.rsplit_once(".tmp.")).and_then(|(_, p)| p.parse::<u32>().ok())
        else {
            continue;
        };
        // A live writer's file stays (another run into the same directory).
        let alive = pid == std::process::id() || Path::new("/proc").join(pid.to_string()).exists();
        if !alive && entry.file_type()?.is_file() {
            std::fs::remove_file(entry.path())?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// Replaces the text between `<!-- {tag}:start -->` and `<!-- {tag}:end -->`
/// in `doc` (appending the section if absent).
#[must_use]
pub fn replace_section(doc: &str, tag: &str, body: &str) -> String {
    let start = format!("<!-- {tag}:start -->");
    let end = format!("<!-- {tag}:end -->");
    match (doc.find(&start), doc.find(&end)) {
        (Some(a), Some(b)) if b > a => format!("{}{start}\n{body}{}", &doc[..a], &doc[b..]),
        _ => format!("{doc}\n{start}\n{body}{end}\n"),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn scratch_roots_of_dead_processes_are_swept_this_one_s_kept() {
        // A PID above the kernel's pid_max (4 194 304) never runs.
        let dead = std::env::temp_dir().join(format!("{}4999997", super::SCRATCH_PREFIX));
        std::fs::create_dir_all(dead.join("left")).unwrap();
        let a = super::scratch_dir("io-a").unwrap();
        std::fs::write(a.join("f"), b"x").unwrap();
        super::sweep_scratch();
        assert!(!dead.exists(), "the dead process's scratch root was swept");
        assert!(a.join("f").exists(), "this process's is kept");
        let again = super::scratch_dir("io-a").unwrap();
        assert_eq!(again, a);
        assert_eq!(std::fs::read_dir(&again).unwrap().count(), 0, "emptied for the new use");
        std::fs::remove_dir_all(a).unwrap();
    }

    #[test]
    fn stale_temporaries_of_dead_writers_are_removed_live_ones_kept() {
        let d = super::scratch_dir("io-stale").unwrap();
        let mine = format!(".checkpoint.bin.tmp.{}", std::process::id());
        // PIDs above the kernel's pid_max (4 194 304) never run.
        for name in [
            ".checkpoint.bin.tmp.4999999",
            ".episodes.csv.tmp.4999998",
            mine.as_str(),
            "checkpoint.bin",
            ".x.tmp.notapid",
        ] {
            std::fs::write(d.join(name), b"x").unwrap();
        }
        assert_eq!(super::remove_stale_temporaries(&d).unwrap(), 2);
        let mut left: Vec<String> =
            std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        left.sort();
        let mut want = vec![".x.tmp.notapid".to_string(), mine, "checkpoint.bin".to_string()];
        want.sort();
        assert_eq!(left, want);
        assert_eq!(super::remove_stale_temporaries(&d.join("missing")).unwrap(), 0);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn replaces_whole_file() {
        let dir = std::env::temp_dir().join(format!("hugdrl-io-{}", std::process::id()));
        let p = dir.join("x.txt");
        super::write_atomic(&p, b"first").unwrap();
        super::write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "no temporary left");
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn sections_are_replaced_in_place() {
        let d = "# B\n<!-- x:start -->\nold\n<!-- x:end -->\ntail\n";
        assert_eq!(super::replace_section(d, "x", "new\n"), "# B\n<!-- x:start -->\nnew\n<!-- x:end -->\ntail\n");
        assert!(super::replace_section("# B\n", "y", "z\n").ends_with("<!-- y:start -->\nz\n<!-- y:end -->\n"));
    }
}
