//! Files written only where they are named: an existing symbolic link is refused,
//! never followed.
//!
//! Every file the project writes (run folder, report, replay, soak, flight
//! recorder, bridge, live view, simulate, bench) is opened here. A run folder is
//! often shared (a results directory, a systemd unit's state directory written as
//! root); a symbolic link left in it as `report.md` or `replay/` would otherwise
//! make the next run overwrite whatever it points to. Here:
//!
//! - a file is opened with `O_NOFOLLOW` (the kernel refuses a link as the last
//!   component, atomically: no check-then-open race) and `O_CLOEXEC`;
//! - a directory the project creates or writes into is refused if it is a link,
//!   and after `mkdir` it is checked again with `lstat` (a link put in its place
//!   between the two is seen);
//! - the error names the path and says why.
//!
//! A link further up (the user's own `--out /data/runs`, itself a link to a
//! disk) is the user's choice and is followed; a link *at* a path the project
//! writes is not. Hard links to files of other users are the kernel's
//! `fs.protected_hardlinks` concern (on by default).

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

/// A file or directory that could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The path is a symbolic link: refused, not followed.
    #[error(
        "{} is a symbolic link: refused (maglev writes only the files it names, never through a link; remove it or give another path)",
        .0.display()
    )]
    Symlink(PathBuf),
    /// The path exists and is not a directory.
    #[error("{} exists and is not a directory", .0.display())]
    NotADirectory(PathBuf),
    /// Any other I/O error, with the path.
    #[error("writing {}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

impl FileError {
    fn io(path: &Path, source: std::io::Error) -> Self {
        FileError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

fn options(append: bool, mode: u32) -> OpenOptions {
    let mut o = OpenOptions::new();
    o.write(true).create(true);
    if append {
        o.append(true);
    } else {
        o.truncate(true);
    }
    o.mode(mode)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC);
    o
}

fn open(path: &Path, append: bool, mode: u32) -> Result<File, FileError> {
    options(append, mode).open(path).map_err(|e| {
        // O_NOFOLLOW on a link as the last component fails with ELOOP.
        if e.raw_os_error() == Some(libc::ELOOP) {
            FileError::Symlink(path.to_path_buf())
        } else {
            FileError::io(path, e)
        }
    })
}

/// Creates (or truncates) `path` for writing; a symbolic link there is refused.
pub fn create(path: &Path) -> Result<File, FileError> {
    open(path, false, 0o644)
}

/// Opens `path` for appending (created if missing); a symbolic link is refused.
pub fn append(path: &Path) -> Result<File, FileError> {
    open(path, true, 0o644)
}

/// Writes `bytes` to `path` (created or truncated); a symbolic link is refused.
pub fn write(path: &Path, bytes: impl AsRef<[u8]>) -> Result<(), FileError> {
    let mut f = create(path)?;
    f.write_all(bytes.as_ref())
        .map_err(|e| FileError::io(path, e))
}

/// [`write`] for a secret (a private key): created mode 0600, and a file that
/// exists is set to 0600 before anything is written into it.
pub fn write_private(path: &Path, bytes: impl AsRef<[u8]>) -> Result<(), FileError> {
    use std::os::unix::fs::PermissionsExt;
    let mut f = open(path, false, 0o600)?;
    f.set_permissions(std::fs::Permissions::from_mode(0o600))
        .map_err(|e| FileError::io(path, e))?;
    f.write_all(bytes.as_ref())
        .map_err(|e| FileError::io(path, e))
}

fn check_dir(path: &Path) -> Result<bool, FileError> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => Err(FileError::Symlink(path.to_path_buf())),
        Ok(m) if m.is_dir() => Ok(true),
        Ok(_) => Err(FileError::NotADirectory(path.to_path_buf())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
        Err(e) => Err(FileError::io(path, e)),
    }
}

/// Makes sure `path` is a directory the project may write into: created (with
/// its missing parents) if absent; refused if it, as named, is a symbolic link.
pub fn dir(path: &Path) -> Result<(), FileError> {
    if check_dir(path)? {
        return Ok(());
    }
    std::fs::create_dir_all(path).map_err(|e| FileError::io(path, e))?;
    if check_dir(path)? {
        Ok(())
    } else {
        Err(FileError::io(
            path,
            std::io::Error::other("vanished after it was created"),
        ))
    }
}

/// Makes sure `path` is a directory of this user's alone (for lock files under a
/// shared `/tmp`): created mode 0700 if absent; refused if it is a symbolic link,
/// owned by another user, or open to others.
pub fn private_dir(path: &Path) -> Result<(), FileError> {
    use std::os::unix::fs::{DirBuilderExt as _, MetadataExt as _};
    if !check_dir(path)? {
        match std::fs::DirBuilder::new().mode(0o700).create(path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(FileError::io(path, e)),
        }
        check_dir(path)?;
    }
    let m = std::fs::symlink_metadata(path).map_err(|e| FileError::io(path, e))?;
    let me = std::fs::metadata("/proc/self")
        .map_err(|e| FileError::io(path, e))?
        .uid();
    if m.uid() != me || m.mode() & 0o077 != 0 {
        return Err(FileError::io(
            path,
            std::io::Error::other(format!(
                "owned by uid {} with mode {:o}: a folder of this user's alone (uid {me}, mode 700) was expected",
                m.uid(),
                m.mode() & 0o777
            )),
        ));
    }
    Ok(())
}

/// Opens `path` to lock it ([`File::try_lock`]) or to map it: read and write, created mode 0600
/// if absent, never truncated; a symbolic link is refused.
pub fn lock_file(path: &Path) -> Result<File, FileError> {
    use std::os::unix::fs::OpenOptionsExt as _;
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
        .open(path)
        .map_err(|e| {
            if e.raw_os_error() == Some(libc::ELOOP) {
                FileError::Symlink(path.to_path_buf())
            } else {
                FileError::io(path, e)
            }
        })
}

/// Removes the files of the folder `dir` whose names start with `prefix` and end
/// with `suffix` (leftovers of a run); returns how many were removed.
pub fn remove_matching(dir: &Path, prefix: &str, suffix: &str) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .flatten()
        .filter(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            name.starts_with(prefix) && name.ends_with(suffix)
        })
        .filter(|e| std::fs::remove_file(e.path()).is_ok())
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("maglev-files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_link_is_refused_and_its_target_untouched() {
        let d = scratch("link");
        let target = d.join("target.txt");
        std::fs::write(&target, "precious").unwrap();
        let link = d.join("report.md");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        for r in [
            write(&link, "x").map(|_| ()),
            append(&link).map(|_| ()),
            create(&link).map(|_| ()),
        ] {
            let e = r.unwrap_err();
            assert!(matches!(e, FileError::Symlink(_)), "{e}");
            assert!(e.to_string().contains("report.md"), "{e}");
        }
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "precious");
        // A dangling link is refused too (it would create the target).
        let dangling = d.join("config.toml");
        std::os::unix::fs::symlink(d.join("nowhere"), &dangling).unwrap();
        assert!(matches!(write(&dangling, "x"), Err(FileError::Symlink(_))));
        assert!(!d.join("nowhere").exists());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_linked_directory_is_refused_a_real_one_used() {
        let d = scratch("dir");
        let elsewhere = d.join("elsewhere");
        std::fs::create_dir(&elsewhere).unwrap();
        let link = d.join("replay");
        std::os::unix::fs::symlink(&elsewhere, &link).unwrap();
        assert!(matches!(dir(&link), Err(FileError::Symlink(_))));
        let real = d.join("a/b");
        dir(&real).unwrap();
        dir(&real).unwrap();
        write(&real.join("f"), "1").unwrap();
        write(&real.join("f"), "22").unwrap();
        assert_eq!(std::fs::read_to_string(real.join("f")).unwrap(), "22");
        let file = d.join("file");
        write(&file, "").unwrap();
        assert!(matches!(dir(&file), Err(FileError::NotADirectory(_))));
        std::fs::remove_dir_all(&d).unwrap();
    }
}
