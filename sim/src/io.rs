//! File output that never leaves a half-written file: write to a temporary
//! file in the same directory, flush it to disk, then rename over the target.

use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` atomically.
///
/// # Errors
/// Any I/O error, with the path in the message; the target is untouched then.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp.{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", path.display())))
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
    fn stale_temporaries_of_dead_writers_are_removed_live_ones_kept() {
        let d = std::env::temp_dir().join(format!("hugdrl-io-stale-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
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
