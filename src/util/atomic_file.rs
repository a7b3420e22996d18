//! Files written complete or not at all.
//!
//! Every file drivebench writes for a user (golden traces, calibrations,
//! recordings, reports) goes through [`write_atomic`]: a reader, or a CI job
//! that is killed half-way, never sees a half-written file.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `file`: into a temporary file in the same directory,
/// synced to disk, then renamed over `file`. On any error the temporary file
/// is removed and `file` is left as it was. Missing parent directories are
/// created.
pub fn write_atomic(file: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(file, |f| f.write_all(bytes))
}

/// [`write_atomic`] for a file written piece by piece: `write` writes it
/// into the temporary file, opened for reading too (an error there leaves
/// `file` as it was).
pub fn write_atomic_with(
    file: &Path,
    write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let mut pending = Pending::create(file)?;
    write(pending.file())?;
    pending.commit()
}

/// A file being written atomically over a longer time than one call (a
/// writer that streams as a replay runs): the temporary file beside
/// `file`, renamed over it by [`Pending::commit`]; dropped uncommitted
/// (an error, a panic, a replay that failed half-way), the temporary file
/// is removed and `file` left as it was.
#[derive(Debug)]
pub struct Pending {
    target: PathBuf,
    tmp: PathBuf,
    file: Option<std::fs::File>,
}

impl Pending {
    /// The temporary file for `file`, created empty (missing parent
    /// directories are created); readable too, for a writer that reads
    /// back what it wrote.
    pub fn create(file: &Path) -> std::io::Result<Pending> {
        let dir = match file.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&dir)?;
        let name = file
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)?;
        Ok(Pending {
            target: file.to_path_buf(),
            tmp,
            file: Some(f),
        })
    }

    /// The temporary file's path (to read back what was written).
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// The temporary file, to write into.
    pub fn file(&mut self) -> &mut std::fs::File {
        self.file.as_mut().expect("open until committed")
    }

    /// Synced to disk and renamed over the target (on an error the
    /// temporary file is removed).
    pub fn commit(mut self) -> std::io::Result<()> {
        let f = self.file.take().expect("open until committed");
        f.sync_all()?;
        drop(f);
        std::fs::rename(&self.tmp, &self.target)?;
        // renamed: nothing left for drop to remove
        self.tmp = PathBuf::new();
        Ok(())
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        if !self.tmp.as_os_str().is_empty() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_the_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("atomic_file_{}", std::process::id()));
        let file = dir.join("sub").join("out.txt");
        write_atomic(&file, b"first").unwrap();
        write_atomic(&file, b"second").unwrap();
        assert_eq!(std::fs::read(&file).unwrap(), b"second");
        let names: Vec<_> = std::fs::read_dir(file.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("out.txt")]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_failed_write_leaves_the_old_file() {
        let dir = std::env::temp_dir().join(format!("atomic_file_fail_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // The target is a non-empty directory: the rename fails.
        let target = dir.join("taken");
        std::fs::create_dir_all(target.join("inside")).unwrap();
        assert!(write_atomic(&target, b"x").is_err());
        assert!(target.join("inside").is_dir());
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("taken")]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_pending_file_dropped_uncommitted_leaves_nothing() {
        use std::io::Write as _;
        let dir = std::env::temp_dir().join(format!("atomic_file_pending_{}", std::process::id()));
        let file = dir.join("out.bin");
        write_atomic(&file, b"old").unwrap();
        let mut p = Pending::create(&file).unwrap();
        p.file().write_all(b"half").unwrap();
        drop(p);
        assert_eq!(std::fs::read(&file).unwrap(), b"old");
        let mut p = Pending::create(&file).unwrap();
        p.file().write_all(b"new").unwrap();
        p.commit().unwrap();
        assert_eq!(std::fs::read(&file).unwrap(), b"new");
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("out.bin")]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
