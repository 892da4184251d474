//! ARCHITECTURE.md's first invariant, the one-way flow, checked on the crates' manifests: each crate may
//! depend only on the Tender crates below it, so the world knows no IPC and no learning, the runtime no
//! learning and the trainer no IPC.

use std::path::Path;

/// Each crate folder and the Tender crates its `[dependencies]` may name.
const ALLOWED: [(&str, &[&str]); 5] = [
    ("world", &[]),
    ("agents", &["tender-world"]),
    ("trainer", &["tender-world", "tender-agents"]),
    ("runtime", &["tender-world", "tender-agents"]),
    (
        "tools",
        &[
            "tender-world",
            "tender-agents",
            "tender-trainer",
            "tender-runtime",
        ],
    ),
];

/// The Tender crates named in a manifest's `[dependencies]` table (not dev-dependencies).
fn tender_dependencies(manifest: &str) -> Vec<String> {
    let doc: toml::Table = manifest.parse().expect("manifest parses");
    doc.get("dependencies")
        .and_then(|d| d.as_table())
        .map(|deps| {
            deps.keys()
                .filter(|k| k.starts_with("tender-"))
                .cloned()
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn crates_depend_only_on_the_crates_below_them() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for (folder, allowed) in ALLOWED {
        let path = root.join(folder).join("Cargo.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        for dep in tender_dependencies(&text) {
            assert!(
                allowed.contains(&dep.as_str()),
                "{}: depends on {dep}, which breaks the one-way flow (allowed: {allowed:?})",
                path.display()
            );
        }
    }
}

#[test]
fn the_dependency_check_sees_a_forbidden_edge() {
    let manifest = "[package]\nname = \"x\"\n[dependencies]\ntender-trainer = { path = \"../trainer\" }\nserde = \"1\"\n";
    assert_eq!(tender_dependencies(manifest), vec!["tender-trainer"]);
}
