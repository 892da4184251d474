//! Times a Swish dense layer right after a faer product, the case that exposed the AVX-to-SSE transition
//! penalty (see `nn::clear_upper_registers`): `cargo run --release -p tender-trainer --example layer_timing`.

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tender_trainer::nn::{Activation, Dense, DenseCache, Init};

fn main() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let rows = 768;
    let input = vec![0.3f32; rows * 266];
    let mut cache = DenseCache::default();
    for activation in [
        Activation::Identity,
        Activation::Swish,
        Activation::LeakyRelu,
    ] {
        let layer = Dense::new(266, 128, activation, Init::KaimingNormal(1.0), &mut rng);
        layer.forward(&input, rows, &mut cache);
        let start = Instant::now();
        for _ in 0..20 {
            layer.forward(&input, rows, &mut cache);
        }
        println!(
            "dense 266->128 {activation:?}, {rows} rows: {:.3} ms",
            start.elapsed().as_secs_f64() * 1e3 / 20.0
        );
    }
}
