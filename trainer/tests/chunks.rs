//! Trajectory chunks as a learner from another process sees them: a collected chunk passes
//! `ChunkView::check`, and each kind of damage is refused with a reason; a learner fed the same chunks
//! ends up with the same networks as the in-process trainer.

use tender_trainer::checkpoint::{Checkpoint, CheckpointMeta};
use tender_trainer::poca::{
    Chunk, EpisodeEnd, Hyperparameters, Learner, Networks, Rollout, Team, Trainer, collect_chunk,
};
use tender_world::Scenario;

const TINY: &str = include_str!("data/tiny-square.toml");

fn setup() -> (Scenario, Hyperparameters) {
    let scenario = Scenario::from_toml(TINY, "tiny.toml").expect("tiny scenario is valid");
    let hyper = Hyperparameters {
        envs: 3,
        time_horizon: 40,
        buffer_size: 300,
        batch_size: 64,
        // Short episodes, so that chunks hold ended episodes and final observations.
        episode_decisions: 15,
        ..Default::default()
    };
    (scenario, hyper)
}

fn collected() -> (Scenario, Hyperparameters, Chunk) {
    let (scenario, hyper) = setup();
    let mut rollout = Rollout::new(&scenario, &hyper, 7);
    let nets = Networks::new(1);
    let mut chunk = Chunk::default();
    collect_chunk(&mut rollout, &nets.actors, &hyper, &mut chunk);
    (scenario, hyper, chunk)
}

#[test]
fn a_collected_chunk_passes_and_damage_is_refused() {
    let (scenario, _, chunk) = collected();
    let team = Team::of(&scenario);
    assert!(chunk.view().finals() > 0, "episodes end inside the chunk");
    chunk
        .view()
        .check(team)
        .expect("a collected chunk fits its team");

    let damaged = |edit: &dyn Fn(&mut Chunk), expect: &str| {
        let mut c = chunk.clone();
        edit(&mut c);
        let err = c.view().check(team).expect_err(expect);
        assert!(err.contains(expect), "`{err}` should mention `{expect}`");
    };
    damaged(&|c| c.obs[0][5] = f32::NAN, "non-finite");
    damaged(&|c| c.log_probs[0] = f32::INFINITY, "non-finite");
    damaged(&|c| c.terminated[2] = 0.5, "end flags");
    damaged(&|c| c.actions.pop().map(drop).unwrap_or(()), "actions");
    damaged(&|c| c.obs[1].truncate(10), "station observations");
    damaged(&|c| c.episodes.truncate(c.episodes.len() - 1), "episodes");
    damaged(
        &|c| {
            let i = c.final_index.iter().position(|&f| f >= 0.0).unwrap();
            c.final_index[i] = -1.0;
        },
        "final index",
    );
    damaged(
        &|c| {
            let n = EpisodeEnd::FLOATS;
            c.episodes.truncate(c.episodes.len() - n);
            let w = c.final_obs[0].len() / (c.view().finals() + 1);
            c.final_obs[0].truncate(c.final_obs[0].len() - w);
            let w = c.final_obs[1].len() / (c.view().finals() + 1);
            c.final_obs[1].truncate(c.final_obs[1].len() - w);
        },
        "episode ends",
    );
    damaged(&|c| c.horizon = 0, "empty chunk");
}

#[test]
fn a_learner_fed_chunks_matches_the_in_process_trainer() {
    let (scenario, hyper) = setup();
    let seed = 11;
    let mut trainer = Trainer::new(&scenario, hyper.clone(), Networks::new(seed), 0, seed);
    let report_in_process = trainer.step();

    // The same rollout and learner, wired by hand as a rollout worker and `tender learner` do.
    let mut rollout = Rollout::new(&scenario, &hyper, seed);
    let mut learner = Learner::new(&scenario, hyper.clone(), Networks::new(seed), 0, seed);
    let mut chunk = Chunk::default();
    while !learner.buffer_full() {
        collect_chunk(&mut rollout, &learner.nets.actors, &hyper, &mut chunk);
        chunk.view().check(learner.team).unwrap();
        learner.accept(&chunk.view());
    }
    let report = learner.update();
    assert_eq!(report.agent_steps, report_in_process.agent_steps);
    assert_eq!(report.episodes, report_in_process.episodes);
    let bytes = |nets: &mut Networks| {
        let meta = CheckpointMeta {
            scenario: "tiny".into(),
            stage: 2,
            agent_steps: 0,
            updates: 0,
            seed: 0,
            hyperparameters: None,
            coverage_goal_level: 0,
        };
        Checkpoint::training(nets, meta).to_bytes()
    };
    assert_eq!(
        bytes(&mut learner.nets),
        bytes(&mut trainer.learner.nets),
        "the same chunks give the same weights"
    );
}
