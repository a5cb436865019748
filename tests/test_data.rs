//! The list of real test files (tests/test-data.sha256, what scripts/fetch_test_data.py
//! downloads) matches ../shared/data file for file and byte for byte.

use sha2::{Digest, Sha256};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn shared() -> PathBuf {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    assert!(
        path.is_dir(),
        "expected the real test data at {} (python3 scripts/fetch_test_data.py fetches it)",
        path.display()
    );
    path
}

fn files_under(root: &Path, dir: &Path, out: &mut BTreeSet<String>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files_under(root, &path, out);
        } else {
            let rel = path
                .strip_prefix(root)
                .unwrap()
                .to_string_lossy()
                .replace('\\', "/");
            out.insert(rel);
        }
    }
}

#[test]
fn manifest_lists_every_shared_file_with_its_sha256() {
    let root = shared();
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/test-data.sha256"),
    )
    .unwrap();
    let mut listed = BTreeSet::new();
    for (i, line) in text.lines().enumerate() {
        let (digest, path) = line
            .split_once("  ")
            .unwrap_or_else(|| panic!("test-data.sha256:{}: not `<sha256>  <path>`", i + 1));
        let bytes = std::fs::read(root.join(path))
            .unwrap_or_else(|e| panic!("test-data.sha256:{}: {path}: {e}", i + 1));
        let got: String = Sha256::digest(&bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!(got, digest, "test-data.sha256:{}: {path}", i + 1);
        listed.insert(path.to_string());
    }
    let mut present = BTreeSet::new();
    files_under(&root, &root, &mut present);
    present.remove("README.md");
    let unlisted: Vec<_> = present.difference(&listed).collect();
    assert!(unlisted.is_empty(), "not in test-data.sha256: {unlisted:?}");
    assert_eq!(listed.len(), 2220);
}
