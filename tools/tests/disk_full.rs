//! A full disk: pictures, recordings, CSVs and checkpoints fail with an error naming the file, and leave
//! nothing half-written behind. The disk is a 16 KiB tmpfs mounted for the test (as root; other users
//! cannot mount one, and the test says so and does nothing).

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::tender;

/// A mounted tmpfs of `size`, unmounted on drop.
struct SmallDisk(PathBuf);

impl SmallDisk {
    fn mount(name: &str, size: &str) -> Option<SmallDisk> {
        // SAFETY: geteuid has no preconditions and touches no memory of ours.
        if unsafe { libc::geteuid() } != 0 {
            eprintln!("disk_full: not root, cannot mount a tmpfs; nothing tested");
            return None;
        }
        let dir = common::temp_dir(name);
        let status = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&dir)
            .status()
            .expect("run mount");
        assert!(
            status.success(),
            "root could not mount a tmpfs on {}",
            dir.display()
        );
        Some(SmallDisk(dir))
    }
    fn files(&self) -> Vec<String> {
        let mut found = Vec::new();
        let mut stack = vec![self.0.clone()];
        while let Some(dir) = stack.pop() {
            for entry in std::fs::read_dir(&dir).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    stack.push(path);
                } else {
                    found.push(path.display().to_string());
                }
            }
        }
        found
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn path(disk: &SmallDisk, name: &str) -> String {
    disk.0.join(name).display().to_string()
}

fn assert_fails_naming(args: &[&str], file: &str) {
    let (ok, stdout, stderr) = tender(args);
    assert!(!ok, "{args:?} succeeded on a full disk: {stdout}");
    assert!(
        stderr.contains(file) && stderr.contains("No space left"),
        "{args:?}: unclear error: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn a_full_disk_gives_clear_errors_and_leaves_no_half_written_file() {
    let Some(disk) = SmallDisk::mount("disk-full", "16k") else {
        return;
    };
    let png = path(&disk, "star.png");
    assert_fails_naming(&["run", "--scenario", "star", "--out", &png], &png);
    assert_eq!(disk.files(), Vec::<String>::new(), "after the picture");

    let mcap = path(&disk, "star.mcap");
    let elsewhere =
        std::env::temp_dir().join(format!("tender-disk-full-{}.png", std::process::id()));
    assert_fails_naming(
        &[
            "run",
            "--scenario",
            "star",
            "--out",
            elsewhere.to_str().unwrap(),
            "--record",
            &mcap,
        ],
        &mcap,
    );
    let _ = std::fs::remove_file(&elsewhere);
    assert_eq!(disk.files(), Vec::<String>::new(), "after the recording");

    // The CSV is smaller than the disk: fill the disk first.
    let filler = path(&disk, "filler");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&filler).unwrap();
        while f.write_all(&[0u8; 1024]).is_ok() {}
    }
    let csv = path(&disk, "eval.csv");
    assert_fails_naming(
        &[
            "eval",
            "--scenarios",
            "star",
            "--planners",
            "greedy",
            "--seeds",
            "1",
            "--csv",
            &csv,
        ],
        &csv,
    );
    assert_eq!(disk.files(), vec![filler.clone()], "after the CSV");
    std::fs::remove_file(&filler).unwrap();

    // A checkpoint of the real networks (about 10 MB) on the 16 KiB disk.
    let mut nets = tender_trainer::Networks::new(0);
    let meta = tender_trainer::checkpoint::CheckpointMeta {
        scenario: "star".into(),
        stage: 1,
        agent_steps: 0,
        updates: 0,
        seed: 0,
        hyperparameters: None,
        coverage_goal_level: 0,
    };
    let file = Path::new(&path(&disk, "run")).join("checkpoint.tck");
    let err = tender_trainer::Checkpoint::training(&mut nets, meta)
        .write(&file)
        .expect_err("a 10 MB checkpoint on a 16 KiB disk")
        .to_string();
    assert!(
        err.contains("checkpoint.tck") && err.contains("No space left"),
        "{err}"
    );
    assert_eq!(disk.files(), Vec::<String>::new(), "after the checkpoint");
}
