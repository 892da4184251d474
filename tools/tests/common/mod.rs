//! Running the `tender` binary from tests, and scratch folders (each test file uses what it needs).
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::Command;

/// Runs `tender` with `args`: (success, stdout, stderr).
pub fn tender(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_tender"))
        .args(args)
        .output()
        .expect("run tender");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A fresh folder for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tender-test-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
