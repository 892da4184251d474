//! Replays the fuzz corpora (`fuzz/corpus/<target>/`, and the crashes found and fixed, kept in
//! `fuzz/regressions/<target>/`) through the target bodies on the stable toolchain: every input must
//! return, none may panic. The seed inputs, written by Tender's own writers, must also still get as far as
//! they are meant to (a target that rejects everything would fuzz nothing).

use std::path::Path;

use tender_tools::fuzz::{self, Reached};

type Target = fn(&[u8]) -> Reached;

const TARGETS: [(&str, Target); 8] = [
    ("scenario_toml", fuzz::scenario_toml),
    ("state_sample", fuzz::state_sample),
    ("action_sample", fuzz::action_sample),
    ("checkpoint", fuzz::checkpoint),
    ("moving_ai", fuzz::moving_ai),
    ("recording", fuzz::recording),
    ("trajectory_sample", fuzz::trajectory_sample),
    ("weights_sample", fuzz::weights_sample),
];

fn target(name: &str) -> Target {
    TARGETS
        .iter()
        .find(|(n, _)| *n == name)
        .unwrap_or_else(|| panic!("no fuzz target `{name}`"))
        .1
}

#[test]
fn seed_inputs_get_as_far_as_they_should() {
    let seeds = fuzz::seeds();
    for (name, _) in TARGETS {
        assert!(seeds.iter().any(|s| s.target == name), "no seed for {name}");
    }
    for seed in seeds {
        let reached = target(seed.target)(&seed.bytes);
        assert_eq!(
            reached, seed.reaches,
            "seed {}/{} got to {reached:?}",
            seed.target, seed.name
        );
    }
}

#[test]
fn a_damaged_seed_is_rejected_without_a_panic() {
    // Every seed cut in half and with a byte flipped in its middle: the targets return (mostly Rejected).
    for seed in fuzz::seeds() {
        let f = target(seed.target);
        let half = &seed.bytes[..seed.bytes.len() / 2];
        f(half);
        let mut flipped = seed.bytes.clone();
        let mid = flipped.len() / 2;
        flipped[mid] ^= 0x5a;
        f(&flipped);
    }
    // A cut state sample never restores a world.
    let state = fuzz::seeds()
        .into_iter()
        .find(|s| s.target == "state_sample")
        .expect("a state seed");
    assert_eq!(
        fuzz::state_sample(&state.bytes[..state.bytes.len() - 1]),
        Reached::Rejected
    );
}

#[test]
fn committed_corpora_and_regressions_replay_without_a_panic() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz");
    let mut replayed = 0;
    for folder in ["corpus", "regressions"] {
        for (name, f) in TARGETS {
            let dir = root.join(folder).join(name);
            let Ok(entries) = std::fs::read_dir(&dir) else {
                continue;
            };
            for entry in entries {
                let path = entry.expect("a corpus entry").path();
                let bytes = std::fs::read(&path).expect("a corpus file");
                f(&bytes);
                replayed += 1;
            }
        }
    }
    assert!(replayed > 0, "no corpus under {}", root.display());
}

/// The crashes fuzzing found, each fixed: the input is now refused (it used to panic or abort).
#[test]
fn the_crashes_found_are_refused() {
    let regression = |target: &str, name: &str| {
        std::fs::read(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../fuzz/regressions")
                .join(target)
                .join(name),
        )
        .expect("a regression input")
    };
    // A state sample whose coarse uncovered counts disagree with its coverage bits: a step underflowed.
    assert_eq!(
        fuzz::state_sample(&regression("state_sample", "comm-uncovered-underflow")),
        Reached::Accepted,
        "the header is fine, the snapshot must be refused"
    );
    // A state sample with a body a huge (finite) distance away: covering around it overflowed a row index.
    assert_eq!(
        fuzz::state_sample(&regression("state_sample", "body-far-outside")),
        Reached::Accepted,
        "the header is fine, the snapshot must be refused"
    );
    // A recording with a damaged record length of 7.7e18 bytes: the mcap crate's reader aborted the process
    // allocating it. Now it is a damaged tail: what came before it is kept, the rest reported.
    let bytes = regression("recording", "record-length-7.7e18");
    match tender_tools::replay::read_bytes(&bytes, "crash.mcap") {
        Ok(recording) => assert!(
            recording.truncated.is_some(),
            "the damaged record must be reported"
        ),
        Err(e) => assert!(e.to_string().contains("crash.mcap"), "{e}"),
    }
    // An uncompressed chunk whose record runs past the chunk's declared size: the mcap crate's reader
    // subtracted past zero (a panic where overflow checks are on). Refused before it is read.
    let bytes = regression("recording", "chunk-record-overruns-chunk");
    let err = tender_tools::replay::read_bytes(&bytes, "crash.mcap")
        .err()
        .expect("a damaged chunk is an error")
        .to_string();
    assert!(err.contains("crash.mcap") && err.contains("chunk"), "{err}");
    // An attachment record whose inner lengths slice past its end: the mcap crate's parser panicked (in
    // release builds too, so `tender replay` did). Replay parses only channels and messages now.
    let bytes = regression("recording", "attachment-lengths-past-end");
    assert!(tender_tools::replay::read_bytes(&bytes, "crash.mcap").is_err());
    // A state header whose worlds x block length overflows: the header check multiplied unchecked.
    assert_eq!(
        fuzz::state_sample(&regression("state_sample", "header-size-overflow")),
        Reached::Rejected
    );
    // A snapshot whose step and collision counters sit at u32::MAX: the next step overflowed them.
    assert_eq!(
        fuzz::state_sample(&regression("state_sample", "counters-at-limit")),
        Reached::Used
    );
}
