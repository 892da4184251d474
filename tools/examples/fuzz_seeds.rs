//! Writes the fuzz targets' seed inputs (`tender_tools::fuzz::seeds`) into `fuzz/corpus/<target>/`, the
//! starting corpus of a campaign (docs/fuzzing.md). Seeds above 64 KiB are left out (the corpus is
//! committed and stays small):
//!   cargo run --release -p tender-tools --example fuzz_seeds -- fuzz/corpus

use std::path::PathBuf;

const MAX_SEED_BYTES: usize = 64 * 1024;

fn main() -> anyhow::Result<()> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "fuzz/corpus".into()),
    );
    for seed in tender_tools::fuzz::seeds() {
        if seed.bytes.len() > MAX_SEED_BYTES {
            println!(
                "{}/{}: {} bytes, left out",
                seed.target,
                seed.name,
                seed.bytes.len()
            );
            continue;
        }
        let folder = dir.join(seed.target);
        std::fs::create_dir_all(&folder)?;
        let path = folder.join(format!("seed-{}", seed.name));
        tender_tools::write_atomically(&path, &seed.bytes)?;
        println!("{}: {} bytes", path.display(), seed.bytes.len());
    }
    Ok(())
}
