//! Writing output files (results, tables, traces, plots) so that nothing written is lost or
//! half-written: the text goes to a temporary file next to the target, is synced, and replaces
//! the target by a rename; the target's directory is created first.

use std::fs;
use std::io::{self, Write};
use std::path::Path;

/// Creates the directory `path` will be written into (as `mkdir -p`), so that a long run can
/// refuse an unwritable output before it starts rather than after.
pub fn prepare(path: &Path) -> io::Result<()> {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => fs::create_dir_all(dir),
        _ => Ok(()),
    }
}

/// Writes `contents` to `path` atomically (module docs).
pub fn write_atomically(path: &Path, contents: &str) -> io::Result<()> {
    prepare(path)?;
    let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(".tmp");
    let tmp = path.with_file_name(tmp_name);
    let written = fs::File::create(&tmp).and_then(|mut file| {
        file.write_all(contents.as_bytes())?;
        file.sync_all()
    });
    let result = written.and_then(|()| fs::rename(&tmp, path));
    if result.is_err() {
        // Best effort: the error that matters is the one returned.
        let _ = fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_in_a_missing_directory_is_written_whole_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("valveless-output-{}", std::process::id()));
        let path = dir.join("a/b/results.json");
        write_atomically(&path, "{}\n").unwrap();
        write_atomically(&path, "{\"x\": 1}\n").unwrap();
        assert_eq!(fs::read_to_string(&path).unwrap(), "{\"x\": 1}\n");
        let names: Vec<_> = fs::read_dir(path.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["results.json"]);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_unwritable_target_is_an_error_and_the_old_file_stays() {
        let dir = std::env::temp_dir().join(format!("valveless-output-ro-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        // A directory where the file should be: the rename fails, nothing is left behind.
        let path = dir.join("taken");
        fs::create_dir_all(path.join("inside")).unwrap();
        assert!(write_atomically(&path, "x").is_err());
        assert!(path.join("inside").is_dir());
        assert!(!dir.join("taken.tmp").exists());
        fs::remove_dir_all(&dir).unwrap();
    }
}
