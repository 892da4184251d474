//! The two-core plumbing of the update, beside `poca.rs` so that the algorithm reads top to bottom: the
//! data-parallel optimizer step (two half-minibatches on two threads, gradients summed before one Adam
//! step) and the critic evaluated over many team rows in parallel batches.

use rayon::prelude::*;
use tender_world::Role;

use crate::nets::*;
use crate::nn::*;
use crate::poca::{LossReport, Networks, StepSettings, Workspace, minibatch_gradients};
use crate::team::{Team, UpdateBuffer, gather_into};

/// What a data-parallel optimizer step keeps between minibatches: a twin of the networks for the second
/// thread, the two half-minibatches and the forward caches of each thread.
#[derive(Default)]
pub struct StepScratch {
    twin: Option<Networks>,
    halves: [UpdateBuffer; 2],
    workspaces: [Workspace; 2],
    values: Vec<f32>,
}

/// Copies the parameter values of `from` into `to` (same architecture) through `flat`.
fn copy_values(from: &mut Networks, to: &mut Networks, flat: &mut Vec<f32>) {
    flat.clear();
    from.visit("", &mut |_, p| flat.extend_from_slice(&p.value));
    let mut at = 0;
    to.visit("", &mut |_, p| {
        let n = p.value.len();
        p.value.copy_from_slice(&flat[at..at + n]);
        at += n;
    });
    to.critic.max_agents = from.critic.max_agents;
}

/// One optimizer step on the team steps `indices` of `buffer`, data-parallel over two halves on two
/// threads (the second half on a twin of the networks; gradients are summed before the step).
#[allow(clippy::too_many_arguments)]
pub fn update_minibatch(
    nets: &mut Networks,
    team: Team,
    buffer: &UpdateBuffer,
    indices: &[usize],
    settings: StepSettings,
    learning_rate: f32,
    curiosity_learning_rate: f32,
    scratch: &mut StepScratch,
) -> LossReport {
    let team_steps = indices.len();
    let half = team_steps / 2;
    let report = if half > 0 && rayon::current_num_threads() > 1 {
        let twin = scratch.twin.get_or_insert_with(|| nets.clone());
        copy_values(nets, twin, &mut scratch.values);
        let [first, second] = &mut scratch.halves;
        gather_into(buffer, team, &indices[..half], first);
        gather_into(buffer, team, &indices[half..], second);
        let [ws_a, ws_b] = &mut scratch.workspaces;
        let (ra, rb) = rayon::join(
            || minibatch_gradients(nets, team, first, settings, ws_a),
            || minibatch_gradients(twin, team, second, settings, ws_b),
        );
        add_gradients(&mut nets.actors[0], &mut twin.actors[0]);
        add_gradients(&mut nets.actors[1], &mut twin.actors[1]);
        add_gradients(&mut nets.critic, &mut twin.critic);
        add_gradients(&mut nets.curiosity[0], &mut twin.curiosity[0]);
        add_gradients(&mut nets.curiosity[1], &mut twin.curiosity[1]);
        twin.zero_grad();
        let mut report = ra;
        report.add(&rb, 1.0);
        report
    } else {
        let [first, _] = &mut scratch.halves;
        gather_into(buffer, team, indices, first);
        minibatch_gradients(nets, team, first, settings, &mut scratch.workspaces[0])
    };
    let mut optimizer = std::mem::take(&mut nets.optimizer);
    optimizer.update(&mut nets.policy_modules(), learning_rate);
    nets.optimizer = optimizer;
    if settings.use_curiosity {
        for role in Role::ALL {
            let r = role.index();
            if team.count(role) > 0 {
                nets.curiosity_optimizers[r]
                    .update(&mut [&mut nets.curiosity[r]], curiosity_learning_rate);
            }
        }
        nets.curiosity_updates += 1;
    }
    report
}

/// Critic values `(rows, STREAMS)` and baselines `(rows · slots, STREAMS)` of many team rows, in parallel
/// batches (bounded memory), with fresh caches.
pub fn critic_in_batches(
    critic: &Critic,
    team: Team,
    obs: &[Vec<f32>; 2],
    actions: &[f32],
    rows: usize,
) -> (Vec<f32>, Vec<f32>) {
    let mut caches = vec![CriticCache::default(); rayon::current_num_threads().max(1)];
    critic_in_batches_with(critic, team, [&obs[0], &obs[1]], actions, rows, &mut caches)
}

/// Splits `items` batches over one persistent cache per thread: batch `i` goes to cache `i mod caches`.
/// Returns the per-batch results in batch order.
pub(crate) fn over_caches<C: Send, R: Send>(
    caches: &mut [C],
    batches: usize,
    work: impl Fn(usize, &mut C) -> R + Sync,
) -> Vec<R> {
    let threads = caches.len().max(1);
    let mut parts: Vec<(usize, R)> = caches
        .par_iter_mut()
        .enumerate()
        .flat_map_iter(|(p, cache)| {
            (p..batches)
                .step_by(threads)
                .map(|i| (i, work(i, cache)))
                .collect::<Vec<_>>()
        })
        .collect();
    parts.sort_by_key(|(i, _)| *i);
    parts.into_iter().map(|(_, r)| r).collect()
}

/// Team rows per critic batch outside the update.
const CRITIC_BATCH: usize = 256;

/// [`critic_in_batches`] reusing one cache per thread (no page faults for fresh buffers on every chunk).
pub fn critic_in_batches_with(
    critic: &Critic,
    team: Team,
    obs: [&[f32]; 2],
    actions: &[f32],
    rows: usize,
    caches: &mut [CriticCache],
) -> (Vec<f32>, Vec<f32>) {
    let slots = team.slots();
    let w = [
        team.workers * team.obs_len(Role::Worker),
        team.stations * team.obs_len(Role::Station),
    ];
    let batches = rows.div_ceil(CRITIC_BATCH);
    let parts = over_caches(caches, batches, |i, cache| {
        let start = i * CRITIC_BATCH;
        let n = CRITIC_BATCH.min(rows - start);
        let absent = vec![0.0; n * slots];
        let batch = TeamBatch {
            team_steps: n,
            workers: team.workers,
            stations: team.stations,
            obs: [
                &obs[0][start * w[0]..(start + n) * w[0]],
                &obs[1][start * w[1]..(start + n) * w[1]],
            ],
            actions: &actions[start * slots * ACTIONS..(start + n) * slots * ACTIONS],
            absent: &absent,
        };
        critic.forward(&batch, cache);
        (
            critic.values(cache).to_vec(),
            critic.baselines(cache).to_vec(),
        )
    });
    let mut values = Vec::with_capacity(rows * STREAMS);
    let mut baselines = Vec::with_capacity(rows * slots * STREAMS);
    for (v, b) in parts {
        values.extend(v);
        baselines.extend(b);
    }
    (values, baselines)
}
