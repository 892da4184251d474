//! The paper's centralized-PPO ablation: one policy that sees the whole map and outputs the joint action.
//!
//! Its observation is a map-wide image (channels: outside or obstacle, uncovered, worker, exhausted worker,
//! station, interferer) at [`GLOBAL_SIDE`]² pixels over the map's bounding square, plus every agent's
//! zero-range vector. The same `simple` visual encoder and a 2 × 128 Swish MLP feed a Gaussian head over all
//! agents' (linear, angular) actions; a twin network without the head is the value function V(s). PPO as in
//! [`crate::poca`] with a single agent: λ-returns, advantage = return − V, clip per action component, clipped
//! value loss, entropy bonus, the same schedules and defaults.

use glam::Vec2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use tender_world::{Action, EnergyMode, Scenario, World, ZERO_RANGE_LEN};

use crate::episodes::{EpisodeClock, FrontierShaping, GoalCurriculum, step_decision};
use crate::nets::{ACTIONS, HIDDEN, VisualCache, VisualEncoder};
use crate::nn::*;
use crate::poca::{
    EpisodeEnd, Hyperparameters, LEARNING_RATE_FLOOR, LossReport, UpdateReport, VALUE_LOSS_WEIGHT,
    bootstrap_value, lambda_returns, linear_schedule, sample_action, scheduled, shuffle,
    standardize,
};

/// Side of the global image in pixels (the `simple` encoder needs at least 20).
pub const GLOBAL_SIDE: usize = 48;
/// Channels of the global image.
pub const GLOBAL_CHANNELS: usize = 6;

/// Which raster cell each global pixel samples (fixed per map).
#[derive(Clone, Debug)]
pub struct GlobalView {
    cells: Vec<Option<(usize, usize)>>,
    origin: Vec2,
    pixel: f32,
}

impl GlobalView {
    pub fn new(world: &World) -> GlobalView {
        let raster = &world.map().raster;
        let (w, h) = (
            raster.cols as f32 * raster.resolution,
            raster.rows as f32 * raster.resolution,
        );
        let side = w.max(h);
        let pixel = side / GLOBAL_SIDE as f32;
        let origin = raster.origin;
        let mut cells = Vec::with_capacity(GLOBAL_SIDE * GLOBAL_SIDE);
        for row in 0..GLOBAL_SIDE {
            for col in 0..GLOBAL_SIDE {
                let p = Vec2::new(
                    origin[0] + (col as f32 + 0.5) * pixel,
                    origin[1] + side - (row as f32 + 0.5) * pixel,
                );
                cells.push(raster.cell_of(p));
            }
        }
        GlobalView {
            cells,
            origin,
            pixel,
        }
    }

    fn pixel_of(&self, p: Vec2) -> Option<usize> {
        let side = self.pixel * GLOBAL_SIDE as f32;
        let col = ((p[0] - self.origin[0]) / self.pixel).floor();
        let row = ((self.origin[1] + side - p[1]) / self.pixel).floor();
        (col >= 0.0 && row >= 0.0 && (col as usize) < GLOBAL_SIDE && (row as usize) < GLOBAL_SIDE)
            .then(|| row as usize * GLOBAL_SIDE + col as usize)
    }

    /// Writes the global image `(GLOBAL_CHANNELS, side, side)` and every agent's zero-range vector.
    pub fn observe(&self, world: &World, image: &mut [f32], vector: &mut [f32]) {
        let plane = GLOBAL_SIDE * GLOBAL_SIDE;
        image.fill(0.0);
        let map = world.map();
        for (i, cell) in self.cells.iter().enumerate() {
            match cell {
                Some((col, row)) if map.inside.get(*col, *row) => {
                    if world.is_uncovered(*col, *row) {
                        image[plane + i] = 1.0;
                    }
                }
                _ => image[i] = 1.0,
            }
        }
        for body in 0..world.body_count() {
            let channel = match world.kind(body) {
                tender_world::BodyKind::Worker if world.is_exhausted(body) => 3,
                tender_world::BodyKind::Worker => 2,
                tender_world::BodyKind::Station => 4,
                tender_world::BodyKind::Interferer => 5,
            };
            if let Some(i) = self.pixel_of(world.position(body)) {
                image[channel * plane + i] = 1.0;
            }
        }
        for agent in 0..world.agent_count() {
            world.write_zero_range(
                agent,
                &mut vector[agent * ZERO_RANGE_LEN..(agent + 1) * ZERO_RANGE_LEN],
            );
        }
    }
}

/// Encoder of the global image, then 2 × (Dense h, Swish) over [code ‖ zero-range vectors], then `out`.
#[derive(Clone, Debug)]
pub struct CentralNet {
    pub agents: usize,
    pub encoder: VisualEncoder,
    pub hidden1: Dense,
    pub hidden2: Dense,
    pub out: Dense,
}

#[derive(Clone, Debug, Default)]
pub struct CentralCache {
    encoder: VisualCache,
    joined: Vec<f32>,
    hidden1: DenseCache,
    hidden2: DenseCache,
    pub out: DenseCache,
}

impl CentralNet {
    pub fn new(agents: usize, outputs: usize, out_init: Init, rng: &mut ChaCha8Rng) -> CentralNet {
        let width = HIDDEN + agents * ZERO_RANGE_LEN;
        CentralNet {
            agents,
            encoder: VisualEncoder::new(GLOBAL_CHANNELS, GLOBAL_SIDE, rng),
            hidden1: Dense::new(
                width,
                HIDDEN,
                Activation::Swish,
                Init::KaimingNormal(1.0),
                rng,
            ),
            hidden2: Dense::new(
                HIDDEN,
                HIDDEN,
                Activation::Swish,
                Init::KaimingNormal(1.0),
                rng,
            ),
            out: Dense::new(HIDDEN, outputs, Activation::Identity, out_init, rng),
        }
    }
    fn width(&self) -> usize {
        HIDDEN + self.agents * ZERO_RANGE_LEN
    }
    pub fn forward(&self, images: &[f32], vectors: &[f32], batch: usize, cache: &mut CentralCache) {
        self.encoder.forward(images, batch, &mut cache.encoder);
        let width = self.width();
        let vlen = self.agents * ZERO_RANGE_LEN;
        fit(&mut cache.joined, batch * width);
        for b in 0..batch {
            let row = &mut cache.joined[b * width..(b + 1) * width];
            row[..HIDDEN].copy_from_slice(&cache.encoder.dense.out[b * HIDDEN..(b + 1) * HIDDEN]);
            row[HIDDEN..].copy_from_slice(&vectors[b * vlen..(b + 1) * vlen]);
        }
        self.hidden1
            .forward(&cache.joined, batch, &mut cache.hidden1);
        self.hidden2
            .forward(&cache.hidden1.out, batch, &mut cache.hidden2);
        self.out.forward(&cache.hidden2.out, batch, &mut cache.out);
    }
    pub fn backward(&mut self, cache: &mut CentralCache, dout: &mut [f32]) {
        let batch = cache.out.rows;
        let mut dh2 = vec![0.0; batch * HIDDEN];
        self.out
            .backward(&cache.hidden2.out, &cache.out, dout, Some(&mut dh2), false);
        let mut dh1 = vec![0.0; batch * HIDDEN];
        self.hidden2.backward(
            &cache.hidden1.out,
            &cache.hidden2,
            &mut dh2,
            Some(&mut dh1),
            false,
        );
        let width = self.width();
        let mut djoined = vec![0.0; batch * width];
        self.hidden1.backward(
            &cache.joined,
            &cache.hidden1,
            &mut dh1,
            Some(&mut djoined),
            false,
        );
        let mut dcode: Vec<f32> = djoined
            .chunks_exact(width)
            .flat_map(|r| r[..HIDDEN].iter().copied())
            .collect();
        self.encoder.backward(&mut cache.encoder, &mut dcode);
    }
}

impl Module for CentralNet {
    fn visit(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.encoder.visit(&format!("{prefix}.encoder"), f);
        self.hidden1.visit(&format!("{prefix}.hidden1"), f);
        self.hidden2.visit(&format!("{prefix}.hidden2"), f);
        self.out.visit(&format!("{prefix}.out"), f);
    }
}

/// The centralized policy (joint-action Gaussian) and its value function.
#[derive(Clone, Debug)]
pub struct CentralNetworks {
    pub policy: CentralNet,
    pub log_std: Param,
    pub value: CentralNet,
    pub optimizer: Adam,
}

impl CentralNetworks {
    pub fn new(agents: usize, seed: u64) -> CentralNetworks {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        CentralNetworks {
            policy: CentralNet::new(agents, agents * ACTIONS, Init::KaimingNormal(0.2), &mut rng),
            log_std: Param::zeros(vec![agents * ACTIONS]),
            value: CentralNet::new(agents, 1, Init::XavierUniform, &mut rng),
            optimizer: Adam::default(),
        }
    }
}

impl Module for CentralNetworks {
    fn visit(&mut self, _prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.policy.visit("central.policy", f);
        f("central.policy.log_std", &mut self.log_std);
        self.value.visit("central.value", f);
    }
}

/// Centralized PPO training: parallel soft-energy worlds, one joint agent per world.
pub struct CentralTrainer {
    pub hyper: Hyperparameters,
    pub nets: CentralNetworks,
    pub agent_steps: u64,
    pub updates: u64,
    agents: usize,
    view: GlobalView,
    worlds: Vec<World>,
    images: Vec<f32>,
    vectors: Vec<f32>,
    rng: ChaCha8Rng,
    next_seed: u64,
    returns_so_far: Vec<f32>,
    finished: Vec<EpisodeEnd>,
    clocks: Vec<EpisodeClock>,
    shaping: Vec<Option<FrontierShaping>>,
    goals: GoalCurriculum,
}

const IMAGE_LEN: usize = GLOBAL_CHANNELS * GLOBAL_SIDE * GLOBAL_SIDE;

impl CentralTrainer {
    pub fn new(scenario: &Scenario, hyper: Hyperparameters, seed: u64) -> CentralTrainer {
        let base = World::new(scenario.clone(), hyper.energy_mode());
        let agents = base.agent_count();
        let view = GlobalView::new(&base);
        let map = std::sync::Arc::clone(base.map_arc());
        let mut worlds = vec![base; hyper.envs];
        for (i, w) in worlds.iter_mut().enumerate() {
            w.reset(seed.wrapping_mul(1_000_003).wrapping_add(i as u64));
        }
        let envs = hyper.envs;
        let mut trainer = CentralTrainer {
            nets: CentralNetworks::new(agents, seed),
            agent_steps: 0,
            updates: 0,
            agents,
            view,
            worlds,
            images: vec![0.0; envs * IMAGE_LEN],
            vectors: vec![0.0; envs * agents * ZERO_RANGE_LEN],
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xc3a7),
            next_seed: seed.wrapping_mul(1_000_003).wrapping_add(envs as u64),
            returns_so_far: vec![0.0; envs],
            finished: Vec::new(),
            clocks: vec![EpisodeClock::default(); envs],
            shaping: FrontierShaping::for_worlds(&map, hyper.frontier_shaping, envs),
            goals: hyper.goal_curriculum(0),
            hyper,
        };
        trainer.observe();
        trainer
    }

    fn observe(&mut self) {
        let vlen = self.agents * ZERO_RANGE_LEN;
        let view = &self.view;
        self.images
            .par_chunks_mut(IMAGE_LEN)
            .zip(self.vectors.par_chunks_mut(vlen))
            .zip(self.worlds.par_iter())
            .for_each(|((image, vector), world)| view.observe(world, image, vector));
    }

    /// Collects `time_horizon` steps of every env, computes returns and advantages, and runs the PPO update.
    pub fn step(&mut self) -> UpdateReport {
        let envs = self.worlds.len();
        let horizon = self.hyper.time_horizon;
        let (a_len, vlen) = (self.agents * ACTIONS, self.agents * ZERO_RANGE_LEN);
        let mut images = Vec::new();
        let mut vectors = Vec::new();
        let mut actions = Vec::new();
        let mut log_probs = Vec::new();
        let mut rewards = Vec::new();
        let mut ended: Vec<Option<usize>> = Vec::new();
        let mut terminated = Vec::new();
        let mut final_images = Vec::new();
        let mut final_vectors = Vec::new();
        let mut rows = 0;
        let mut cache = CentralCache::default();
        while rows * self.agents <= self.hyper.buffer_size {
            for _ in 0..horizon {
                images.extend_from_slice(&self.images);
                vectors.extend_from_slice(&self.vectors);
                self.nets
                    .policy
                    .forward(&self.images, &self.vectors, envs, &mut cache);
                let mapping = self.hyper.action_mapping;
                let mut env_actions: Vec<Action> = vec![[0.0; 2]; envs * self.agents];
                for e in 0..envs {
                    let mut raw = vec![0.0; a_len];
                    let mut lp = vec![0.0; a_len];
                    sample_action(
                        &cache.out.out[e * a_len..(e + 1) * a_len],
                        &self.nets.log_std.value,
                        &mut self.rng,
                        &mut raw,
                        &mut lp,
                    );
                    for k in 0..self.agents {
                        env_actions[e * self.agents + k] =
                            [mapping.apply(raw[2 * k]), mapping.apply(raw[2 * k + 1])];
                    }
                    actions.extend_from_slice(&raw);
                    log_probs.extend_from_slice(&lp);
                }
                let agents = self.agents;
                let (rules, goal) = (self.hyper.episode_rules(), self.goals.goal());
                let results: Vec<_> = self
                    .worlds
                    .par_iter_mut()
                    .zip(self.clocks.par_iter_mut())
                    .zip(self.shaping.par_iter_mut())
                    .enumerate()
                    .map(|(e, ((w, clock), shaping))| {
                        let actions = &env_actions[e * agents..(e + 1) * agents];
                        step_decision(w, actions, rules, goal, clock, shaping.as_mut())
                    })
                    .collect();
                self.observe();
                let mut reset = false;
                for (e, r) in results.iter().enumerate() {
                    rewards.push(r.reward);
                    terminated.push(r.terminated);
                    self.returns_so_far[e] += r.reward;
                    if r.ended() {
                        ended.push(Some(final_images.len() / IMAGE_LEN));
                        final_images
                            .extend_from_slice(&self.images[e * IMAGE_LEN..(e + 1) * IMAGE_LEN]);
                        final_vectors.extend_from_slice(&self.vectors[e * vlen..(e + 1) * vlen]);
                        let w = &mut self.worlds[e];
                        self.finished.push(EpisodeEnd {
                            extrinsic_return: self.returns_so_far[e],
                            coverage: w.coverage(),
                            t_finish: w.t_finish(),
                            steps: w.steps(),
                            success: r.terminated,
                        });
                        self.goals.record(r.terminated);
                        self.returns_so_far[e] = 0.0;
                        w.reset(self.next_seed);
                        self.next_seed += 1;
                        reset = true;
                    } else {
                        ended.push(None);
                    }
                }
                if reset {
                    self.observe();
                }
                rows += envs;
            }
            // Mark the chunk's last row of every env as a cut that bootstraps on the current state.
            let tail = final_images.len() / IMAGE_LEN;
            final_images.extend_from_slice(&self.images);
            final_vectors.extend_from_slice(&self.vectors);
            for e in 0..envs {
                let i = rows - envs + e;
                if ended[i].is_none() {
                    ended[i] = Some(tail + e);
                    terminated[i] = false;
                }
            }
        }
        // Values of every row and of every cut's next state.
        let value_of = |net: &CentralNet, images: &[f32], vectors: &[f32], n: usize| -> Vec<f32> {
            let starts: Vec<usize> = (0..n).step_by(256).collect();
            starts
                .par_iter()
                .flat_map_iter(|&s| {
                    let m = 256.min(n - s);
                    let mut cache = CentralCache::default();
                    net.forward(
                        &images[s * IMAGE_LEN..(s + m) * IMAGE_LEN],
                        &vectors[s * vlen..(s + m) * vlen],
                        m,
                        &mut cache,
                    );
                    cache.out.out.clone()
                })
                .collect()
        };
        let values = value_of(&self.nets.value, &images, &vectors, rows);
        let next_values = value_of(
            &self.nets.value,
            &final_images,
            &final_vectors,
            final_images.len() / IMAGE_LEN,
        );
        let mut returns = vec![0.0; rows];
        for e in 0..envs {
            let mut seg: Vec<usize> = Vec::new();
            for t in 0..rows / envs {
                let i = t * envs + e;
                seg.push(i);
                if let Some(f) = ended[i] {
                    let interrupted = !terminated[i];
                    let bootstrap = bootstrap_value(true, true, interrupted, false, next_values[f]);
                    let r: Vec<f32> = seg.iter().map(|&i| rewards[i]).collect();
                    let v: Vec<f32> = seg.iter().map(|&i| values[i]).collect();
                    let mut out = vec![0.0; seg.len()];
                    lambda_returns(
                        &r,
                        &v,
                        bootstrap,
                        self.hyper.gamma,
                        self.hyper.lambd,
                        &mut out,
                    );
                    for (&i, g) in seg.iter().zip(out) {
                        returns[i] = g;
                    }
                    seg.clear();
                }
            }
        }
        let mut advantages: Vec<f32> = returns.iter().zip(&values).map(|(g, v)| g - v).collect();
        standardize(&mut advantages);
        self.agent_steps += (rows * self.agents) as u64;
        let losses = self.update(
            &images,
            &vectors,
            &actions,
            &log_probs,
            &returns,
            &values,
            &advantages,
            rows,
        );
        self.updates += 1;
        let ended_episodes = std::mem::take(&mut self.finished);
        let n = ended_episodes.len();
        UpdateReport {
            update: self.updates,
            agent_steps: self.agent_steps,
            losses,
            learning_rate: linear_schedule(
                self.hyper.learning_rate,
                LEARNING_RATE_FLOOR,
                self.agent_steps,
                self.hyper.max_steps,
            ),
            episodes: n,
            mean_return: (n > 0).then(|| {
                ended_episodes
                    .iter()
                    .map(|e| e.extrinsic_return)
                    .sum::<f32>()
                    / n as f32
            }),
            mean_coverage: (n > 0)
                .then(|| ended_episodes.iter().map(|e| e.coverage).sum::<f64>() / n as f64),
            ..Default::default()
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn update(
        &mut self,
        images: &[f32],
        vectors: &[f32],
        actions: &[f32],
        log_probs: &[f32],
        returns: &[f32],
        old_values: &[f32],
        advantages: &[f32],
        rows: usize,
    ) -> LossReport {
        let h = &self.hyper;
        let (lr, epsilon, beta) = scheduled(h, self.agent_steps);
        let (a_len, vlen) = (self.agents * ACTIONS, self.agents * ZERO_RANGE_LEN);
        let batch = (h.batch_size / self.agents).max(1);
        let mut order: Vec<usize> = (0..rows).collect();
        let mut report = LossReport::default();
        let mut steps = 0;
        let (mut pc, mut vc) = (CentralCache::default(), CentralCache::default());
        for _ in 0..h.num_epoch {
            shuffle(&mut order, &mut self.rng);
            for m in 0..rows / batch {
                let idx = &order[m * batch..(m + 1) * batch];
                let img: Vec<f32> = idx
                    .iter()
                    .flat_map(|&i| images[i * IMAGE_LEN..(i + 1) * IMAGE_LEN].iter().copied())
                    .collect();
                let vec_: Vec<f32> = idx
                    .iter()
                    .flat_map(|&i| vectors[i * vlen..(i + 1) * vlen].iter().copied())
                    .collect();
                let n = batch as f32;
                let comps = a_len as f32;
                self.nets.policy.forward(&img, &vec_, batch, &mut pc);
                let mut dmean = vec![0.0; batch * a_len];
                for (b, &i) in idx.iter().enumerate() {
                    for a in 0..a_len {
                        let (raw, mu, ls) = (
                            actions[i * a_len + a],
                            pc.out.out[b * a_len + a],
                            self.nets.log_std.value[a],
                        );
                        let ratio =
                            (gaussian_log_prob(raw, mu, ls) - log_probs[i * a_len + a]).exp();
                        let unclipped = ratio * advantages[i];
                        let clipped = ratio.clamp(1.0 - epsilon, 1.0 + epsilon) * advantages[i];
                        report.policy -= unclipped.min(clipped) / (n * comps);
                        if unclipped <= clipped {
                            let (dmu, dls) = gaussian_log_prob_grad(raw, mu, ls);
                            let dlogp = -unclipped / (n * comps);
                            dmean[b * a_len + a] = dlogp * dmu;
                            self.nets.log_std.grad[a] += dlogp * dls;
                        }
                    }
                }
                for a in 0..a_len {
                    let (ent, dent) = gaussian_entropy(self.nets.log_std.value[a]);
                    report.entropy += ent / comps;
                    self.nets.log_std.grad[a] -= beta * dent / comps;
                }
                self.nets.policy.backward(&mut pc, &mut dmean);
                self.nets.value.forward(&img, &vec_, batch, &mut vc);
                let mut dvalue = vec![0.0; batch];
                for (b, &i) in idx.iter().enumerate() {
                    let (v, old, g) = (vc.out.out[b], old_values[i], returns[i]);
                    let clipped = old + (v - old).clamp(-epsilon, epsilon);
                    let (plain, limited) = ((g - v).powi(2), (g - clipped).powi(2));
                    report.value += plain.max(limited) / n;
                    dvalue[b] = if plain >= limited {
                        VALUE_LOSS_WEIGHT * -2.0 * (g - v) / n
                    } else if (v - old).abs() < epsilon {
                        VALUE_LOSS_WEIGHT * -2.0 * (g - clipped) / n
                    } else {
                        0.0
                    };
                }
                self.nets.value.backward(&mut vc, &mut dvalue);
                let mut optimizer = std::mem::take(&mut self.nets.optimizer);
                optimizer.update(&mut [&mut self.nets], lr);
                self.nets.optimizer = optimizer;
                steps += 1;
            }
        }
        let k = 1.0 / steps.max(1) as f32;
        LossReport {
            policy: report.policy * k,
            value: report.value * k,
            entropy: report.entropy * k,
            ..Default::default()
        }
    }

    /// Deterministic evaluation in hard energy mode, one episode per seed.
    pub fn evaluate(&self, scenario: &Scenario, seeds: &[u64]) -> Vec<crate::planner::EvalOutcome> {
        let vlen = self.agents * ZERO_RANGE_LEN;
        seeds
            .par_iter()
            .map(|&seed| {
                let mut world = World::new(scenario.clone(), EnergyMode::Hard);
                world.reset(seed);
                let mut image = vec![0.0; IMAGE_LEN];
                let mut vector = vec![0.0; vlen];
                let mut cache = CentralCache::default();
                let mut actions = vec![[0.0f32; 2]; self.agents];
                let (period, mapping) =
                    (self.hyper.decision_period.max(1), self.hyper.action_mapping);
                while !world.terminated() && !world.truncated() {
                    if !world.steps().is_multiple_of(period) {
                        world.step(&actions);
                        continue;
                    }
                    self.view.observe(&world, &mut image, &mut vector);
                    self.nets.policy.forward(&image, &vector, 1, &mut cache);
                    for (k, a) in actions.iter_mut().enumerate() {
                        *a = [
                            mapping.apply(cache.out.out[2 * k]),
                            mapping.apply(cache.out.out[2 * k + 1]),
                        ];
                    }
                    world.step(&actions);
                }
                crate::planner::EvalOutcome {
                    seed,
                    t_finish: world.t_finish(),
                    coverage: world.coverage(),
                    steps: world.steps(),
                }
            })
            .collect()
    }
}
