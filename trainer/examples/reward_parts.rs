//! Sums each reward part over episodes of a policy that draws Gaussian raw actions (σ = 1, mean 0, as an
//! untrained actor does): which terms dominate what a fresh policy sees.
//! `cargo run --release -p tender-trainer --example reward_parts -- star 1`

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tender_trainer::nets::ActionMapping;
use tender_trainer::nn::standard_normal;
use tender_world::{EnergyMode, RewardParts, Scenario, World};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map_or("star", |s| s.as_str());
    let stage: u32 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(2);
    let scenario =
        tender_trainer::poca::stage_scenario(Scenario::load(name).expect("scenario"), stage);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut total = RewardParts::default();
    let steps = 3000;
    let mut world = World::new(scenario, EnergyMode::Soft);
    world.reset(0);
    let mut actions = vec![[0.0f32; 2]; world.agent_count()];
    for _ in 0..steps {
        for a in actions.iter_mut() {
            *a = [
                ActionMapping::Clip.apply(standard_normal(&mut rng)),
                ActionMapping::Clip.apply(standard_normal(&mut rng)),
            ];
        }
        let r = world.step(&actions).parts;
        total.cover += r.cover;
        total.energy += r.energy;
        total.collision += r.collision;
        total.time += r.time;
        total.finish += r.finish;
    }
    println!(
        "{name} stage {stage}, {steps} steps of Gaussian actions: cover {:.3}, energy {:.3}, collision {:.3}, time {:.3}, coverage {:.1}%",
        total.cover,
        total.energy,
        total.collision,
        total.time,
        world.coverage() * 100.0
    );
}
