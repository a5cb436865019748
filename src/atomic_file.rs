//! Files written whole or not at all: every output goes to `<name>.tmp` beside its target and is
//! renamed into place only when complete, so an error or a crash never leaves a half-written
//! file under the real name.

use std::io::Write as _;
use std::path::{Path, PathBuf};

/// The temporary sibling used while writing `path` (`out.rrd` -> `out.rrd.tmp`).
pub fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Runs `write` on the temporary sibling of `path`, then renames it into place; on an error
/// from `write` or from the rename the temporary file is removed. `rename_err` turns an I/O
/// error of the rename into the caller's error type.
pub fn write_via_tmp<T, E>(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<T, E>,
    rename_err: impl FnOnce(std::io::Error) -> E,
) -> Result<T, E> {
    let tmp = tmp_path(path);
    let result = write(&tmp).and_then(|v| {
        std::fs::rename(&tmp, path).map_err(rename_err)?;
        Ok(v)
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Writes `bytes` to `path` via its temporary sibling (synced before the rename).
pub fn write_bytes(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_via_tmp(
        path,
        |tmp| {
            let mut f = std::fs::File::create(tmp)?;
            f.write_all(bytes)?;
            f.sync_all()
        },
        |e| e,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_leaves_neither_file_and_a_good_one_replaces_the_target() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.txt");
        std::fs::write(&path, "old").unwrap();
        let r: Result<(), std::io::Error> = write_via_tmp(
            &path,
            |tmp| {
                std::fs::write(tmp, "half")?;
                Err(std::io::Error::other("failed midway"))
            },
            |e| e,
        );
        assert!(r.is_err());
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
        assert!(!tmp_path(&path).exists());
        write_bytes(&path, b"new").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
        assert!(!tmp_path(&path).exists());
    }
}
