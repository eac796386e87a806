//! Reading and writing the user's files when they may not be files: every input is
//! read through a reader that stops at the size limit (a character device such as
//! `/dev/zero`, a FIFO or a file that grows while it is read never exhausts memory),
//! and every output goes to the kind of file the path names: a regular file (or a new
//! one) is replaced atomically (a temporary file and a rename), a character device or a
//! FIFO is written through (the user asked for it: `-o /dev/stdout`, a pipe), a
//! symbolic link's target is replaced through the link (the link stays), and anything
//! else (a folder, a socket, a block device) is refused. Nothing is ever renamed over a
//! file that is not a regular file.

use std::fs::{File, OpenOptions};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};

/// Why a bounded read failed.
#[derive(Debug)]
pub enum ReadError {
    Io(io::Error),
    /// More than the limit: `len` is the size the file's metadata gave (a regular
    /// file, refused before any read), `None` when the read stopped at the limit.
    TooLarge {
        len: Option<u64>,
    },
}

/// Reads at most `max` bytes of `path`: a regular file larger than `max` is refused from
/// its metadata, and any file (a device, a FIFO, a file growing) is read through a
/// reader that stops one byte past `max`.
pub fn read_bounded(path: &Path, max: u64) -> Result<Vec<u8>, ReadError> {
    let f = File::open(path).map_err(ReadError::Io)?;
    let meta = f.metadata().map_err(ReadError::Io)?;
    if meta.is_dir() {
        return Err(ReadError::Io(io::Error::new(
            io::ErrorKind::IsADirectory,
            "it is a folder",
        )));
    }
    if meta.is_file() && meta.len() > max {
        return Err(ReadError::TooLarge {
            len: Some(meta.len()),
        });
    }
    let cap = if meta.is_file() {
        meta.len().min(max) as usize
    } else {
        0
    };
    let mut out = Vec::with_capacity(cap);
    f.take(max.saturating_add(1))
        .read_to_end(&mut out)
        .map_err(ReadError::Io)?;
    if out.len() as u64 > max {
        return Err(ReadError::TooLarge { len: None });
    }
    Ok(out)
}

/// What a path names, for writing.
enum Target {
    /// A regular file, or nothing yet: replaced atomically at this path.
    Replace(PathBuf),
    /// A character device or a FIFO: written through.
    Through,
}

#[cfg(unix)]
fn is_stream(ft: &std::fs::FileType) -> bool {
    use std::os::unix::fs::FileTypeExt;
    ft.is_char_device() || ft.is_fifo()
}

#[cfg(not(unix))]
fn is_stream(_: &std::fs::FileType) -> bool {
    false
}

fn kind(ft: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if ft.is_block_device() {
            return "a block device";
        }
        if ft.is_socket() {
            return "a socket";
        }
    }
    if ft.is_dir() {
        "a folder"
    } else {
        "not a regular file"
    }
}

fn refuse(what: &str) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidInput,
        format!("it is {what}; asmkb writes regular files, character devices and FIFOs"),
    )
}

/// Where to write `path`: links followed (up to 40, as the kernel does) to what they
/// name.
fn target(path: &Path) -> io::Result<Target> {
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        let meta = match std::fs::symlink_metadata(&p) {
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                if p != path {
                    return Err(io::Error::new(
                        io::ErrorKind::NotFound,
                        format!(
                            "it is a symbolic link to {}, which does not exist",
                            p.display()
                        ),
                    ));
                }
                return Ok(Target::Replace(p));
            }
            r => r?,
        };
        let ft = meta.file_type();
        if ft.is_symlink() {
            let to = std::fs::read_link(&p)?;
            p = match p.parent() {
                Some(dir) if to.is_relative() => dir.join(to),
                _ => to,
            };
            continue;
        }
        if ft.is_file() {
            return Ok(Target::Replace(p));
        }
        if is_stream(&ft) {
            return Ok(Target::Through);
        }
        return Err(refuse(kind(&ft)));
    }
    Err(io::Error::other("too many levels of symbolic links"))
}

/// Writes `bytes` to `path` as the module documentation says: a regular file (or a new
/// one, or the regular file a link names) through a temporary file `.NAME.tmp-PID` in
/// its folder, synced, renamed over it, and the folder synced; a character device or a
/// FIFO written through; anything else refused. On failure a regular `path` is
/// untouched and the temporary file removed.
pub fn write_file(path: &Path, bytes: &[u8]) -> io::Result<()> {
    match target(path)? {
        Target::Through => {
            let mut f = OpenOptions::new().write(true).open(path)?;
            f.write_all(bytes)?;
            f.flush()
        }
        Target::Replace(real) => replace(&real, bytes),
    }
}

fn replace(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    if std::fs::symlink_metadata(&tmp).is_ok_and(|m| !m.is_dir()) {
        let _ = std::fs::remove_file(&tmp);
    }
    OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .and_then(|mut f| {
            let r = f.write_all(bytes).and_then(|_| f.sync_all());
            if r.is_err() {
                let _ = std::fs::remove_file(&tmp);
            }
            r
        })?;
    // the path may have changed kind while the file was written: never rename over
    // what is not a regular file
    match std::fs::symlink_metadata(path) {
        Ok(m) if !m.file_type().is_file() => {
            let _ = std::fs::remove_file(&tmp);
            return Err(refuse(kind(&m.file_type())));
        }
        _ => {}
    }
    std::fs::rename(&tmp, path).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })?;
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bounded_read_stops_at_the_limit() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f");
        std::fs::write(&p, b"12345").unwrap();
        assert_eq!(read_bounded(&p, 5).unwrap(), b"12345");
        assert!(matches!(
            read_bounded(&p, 4),
            Err(ReadError::TooLarge { len: Some(5) })
        ));
        #[cfg(unix)]
        assert!(matches!(
            read_bounded(Path::new("/dev/zero"), 1000),
            Err(ReadError::TooLarge { len: None })
        ));
        assert!(matches!(
            read_bounded(dir.path(), 10),
            Err(ReadError::Io(_))
        ));
    }

    #[cfg(unix)]
    #[test]
    fn a_link_is_written_through_and_kept() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().join("real.txt");
        std::fs::write(&real, b"old").unwrap();
        let link = dir.path().join("link.txt");
        std::os::unix::fs::symlink("real.txt", &link).unwrap();
        write_file(&link, b"new").unwrap();
        assert!(
            std::fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(std::fs::read(&real).unwrap(), b"new");
        let dangling = dir.path().join("dangling");
        std::os::unix::fs::symlink("nowhere/x", &dangling).unwrap();
        assert!(write_file(&dangling, b"x").is_err());
        assert!(write_file(dir.path(), b"x").is_err());
    }
}
