//! Checkpoint round trips and the errors of corrupt, truncated and mismatched files.

use tender_trainer::checkpoint::{Checkpoint, CheckpointMeta};
use tender_trainer::nn::Module;
use tender_trainer::poca::Networks;

fn meta() -> CheckpointMeta {
    CheckpointMeta {
        scenario: "star".into(),
        stage: 1,
        agent_steps: 123,
        updates: 4,
        seed: 7,
        hyperparameters: None,
        coverage_goal_level: 0,
    }
}

fn temp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("tender-ckpt-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("file.tck")
}

fn params(nets: &mut Networks) -> Vec<f32> {
    let mut out = Vec::new();
    nets.visit("", &mut |_, p| out.extend_from_slice(&p.value));
    out
}

#[test]
fn training_checkpoint_round_trips_weights_and_optimizer_state() {
    let mut nets = Networks::new(1);
    nets.critic.max_agents = 3.0;
    nets.optimizer.step = 9;
    let path = temp("roundtrip");
    Checkpoint::training(&mut nets, meta())
        .write(&path)
        .unwrap();
    let loaded = Checkpoint::read(&path).unwrap();
    assert_eq!(loaded.header.scenario, "star");
    assert_eq!(loaded.header.agent_steps, 123);
    let mut other = Networks::new(2);
    assert_ne!(params(&mut nets), params(&mut other));
    assert!(loaded.load_networks(&mut other).unwrap());
    assert_eq!(params(&mut nets), params(&mut other));
    assert_eq!(other.critic.max_agents, 3.0);
    assert_eq!(other.optimizer.step, 9);
}

#[test]
fn policy_file_holds_only_actors() {
    let mut nets = Networks::new(1);
    let path = temp("policy");
    Checkpoint::policy(&mut nets, meta()).write(&path).unwrap();
    let loaded = Checkpoint::read(&path).unwrap();
    assert!(loaded.tensors.keys().all(|k| k.starts_with("actor.")));
    let mut other = Networks::new(2);
    assert!(
        !loaded.load_networks(&mut other).unwrap(),
        "no training state in a policy file"
    );
    let mut a = Vec::new();
    let mut b = Vec::new();
    nets.actors[0].visit("", &mut |_, p| a.extend_from_slice(&p.value));
    other.actors[0].visit("", &mut |_, p| b.extend_from_slice(&p.value));
    assert_eq!(a, b);
}

#[test]
fn corrupt_truncated_and_foreign_files_fail_clearly() {
    let mut nets = Networks::new(1);
    let bytes = Checkpoint::policy(&mut nets, meta()).to_bytes();
    let path = std::path::Path::new("x.tck");
    let mut flipped = bytes.clone();
    let middle = flipped.len() / 2;
    flipped[middle] ^= 0x40;
    let err = Checkpoint::from_bytes(&flipped, path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("x.tck") && err.contains("checksum"), "{err}");
    let err = Checkpoint::from_bytes(&bytes[..bytes.len() / 3], path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("checksum"), "{err}");
    let err = Checkpoint::from_bytes(b"PK\x03\x04 this is a zip file, not a checkpoint", path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("magic"), "{err}");
    let mut future = bytes.clone();
    future[8] = 99;
    let err = Checkpoint::from_bytes(&future, path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("format version 99"), "{err}");
    let err = Checkpoint::read(std::path::Path::new("/nonexistent/dir/none.tck"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("/nonexistent/dir/none.tck"), "{err}");
}

#[test]
fn a_tensor_of_the_wrong_shape_is_named() {
    let mut nets = Networks::new(1);
    let mut checkpoint = Checkpoint::policy(&mut nets, meta());
    let name = "actor.worker.hidden2.weight".to_string();
    let entry = checkpoint.tensors.get_mut(&name).unwrap();
    entry.0 = vec![128, 64];
    entry.1.truncate(128 * 64);
    for info in &mut checkpoint.header.tensors {
        if info.name == name {
            info.shape = vec![128, 64];
        }
    }
    let bytes = checkpoint.to_bytes();
    let loaded = Checkpoint::from_bytes(&bytes, std::path::Path::new("bad.tck")).unwrap();
    let err = loaded
        .load_networks(&mut Networks::new(3))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("bad.tck")
            && err.contains(&name)
            && err.contains("[128, 64]")
            && err.contains("[128, 128]"),
        "{err}"
    );
}
