//! Writing files so that nothing is half-written: every file Tender writes whole (checkpoints, pictures,
//! CSVs, configs, status files) goes through [`write_atomically`], and every file written in pieces (MCAP
//! recordings) asks [`write_target`] where its bytes go.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Where the bytes of a file written to a user's path go.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum WriteTarget {
    /// The path is a device, a FIFO or a socket (`/dev/null`, `/dev/stdout`, a named pipe): write to it in
    /// place. Renaming a temporary file over it would replace `/dev/null` with a regular file, which breaks
    /// every later program on the machine that writes there (and, read as input, feeds them its contents).
    InPlace,
    /// A regular file (or none yet): write a temporary file next to this path and rename it over the path.
    /// Symbolic links are resolved first, so a link stays a link and its target gets the new contents.
    Replace(PathBuf),
}

/// Decides how a whole file is written to `path` (see [`WriteTarget`]).
pub fn write_target(path: &Path) -> std::io::Result<WriteTarget> {
    match std::fs::metadata(path) {
        Ok(meta) if !meta.is_file() && !meta.is_dir() => Ok(WriteTarget::InPlace),
        Ok(_) => Ok(WriteTarget::Replace(std::fs::canonicalize(path)?)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            // A dangling symbolic link: write where it points, as `>` in a shell would.
            match std::fs::read_link(path) {
                Ok(to) => Ok(WriteTarget::Replace(
                    path.parent().unwrap_or(Path::new(".")).join(to),
                )),
                Err(_) => Ok(WriteTarget::Replace(path.to_path_buf())),
            }
        }
        Err(e) => Err(e),
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder, synced, then renamed over `path`,
/// so that a reader (or a crash) never sees half a file. Creates the folder if needed; on an error the
/// temporary file is removed and `path` is untouched. A device, FIFO or socket is written in place
/// ([`WriteTarget::InPlace`]).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let path = match write_target(path)? {
        WriteTarget::InPlace => {
            return std::fs::OpenOptions::new()
                .write(true)
                .open(path)?
                .write_all(bytes);
        }
        WriteTarget::Replace(path) => path,
    };
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file path"))?;
    std::fs::create_dir_all(dir)?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, &path)
    };
    write().inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::FileTypeExt;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("tender-files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_regular_file_is_replaced_whole() {
        let dir = scratch("regular");
        let path = dir.join("out.csv");
        std::fs::write(&path, b"old contents, longer than the new").unwrap();
        write_atomically(&path, b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(leftovers.len(), 1, "no temporary file is left behind");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_fifo_is_written_in_place_and_stays_a_fifo() {
        let dir = scratch("fifo");
        let fifo = dir.join("pipe");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        if !made.is_ok_and(|s| s.success()) {
            eprintln!("mkfifo is not available; skipping");
            return;
        }
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::read(fifo).unwrap())
        };
        write_atomically(&fifo, b"through the pipe").unwrap();
        assert_eq!(reader.join().unwrap(), b"through the pipe");
        let kind = std::fs::symlink_metadata(&fifo).unwrap().file_type();
        assert!(kind.is_fifo(), "the FIFO was replaced by {kind:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_device_is_written_in_place() {
        // /dev/null is the case that matters: replacing it breaks the machine.
        let null = Path::new("/dev/null");
        let Ok(meta) = std::fs::metadata(null) else {
            return;
        };
        if !meta.file_type().is_char_device() {
            eprintln!("/dev/null is not a character device on this machine; skipping");
            return;
        }
        assert_eq!(write_target(null).unwrap(), WriteTarget::InPlace);
        write_atomically(null, b"discarded").unwrap();
        assert!(
            std::fs::metadata(null)
                .unwrap()
                .file_type()
                .is_char_device()
        );
    }

    #[test]
    fn a_symbolic_link_stays_a_link_and_its_target_changes() {
        let dir = scratch("link");
        let target = dir.join("real.csv");
        let link = dir.join("latest.csv");
        std::fs::write(&target, b"old").unwrap();
        std::os::unix::fs::symlink("real.csv", &link).unwrap();
        write_atomically(&link, b"new").unwrap();
        assert!(
            std::fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(std::fs::read(&target).unwrap(), b"new");
        // A dangling link: the file is created where it points.
        let dangling = dir.join("next.csv");
        std::os::unix::fs::symlink("created.csv", &dangling).unwrap();
        write_atomically(&dangling, b"made").unwrap();
        assert!(
            std::fs::symlink_metadata(&dangling)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(std::fs::read(dir.join("created.csv")).unwrap(), b"made");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
