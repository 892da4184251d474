//! Every layer, the actor, the critic, the curiosity module and the whole POCA objective against central
//! finite differences. Networks are f32, so each check compares the sampled analytic and numeric gradients
//! as vectors: ‖a − n‖ / ‖a + n‖ must be small (a rare LeakyReLU kink inside ±h cannot fail it alone).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tender_trainer::nets::*;
use tender_trainer::nn::*;
use tender_trainer::poca::*;
use tender_world::{ObservationLayout, Role};

const STEP: f32 = 2e-3;
const TOLERANCE: f64 = 2e-2;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn random_vec(n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
}

fn relative_error(analytic: &[f64], numeric: &[f64]) -> f64 {
    let diff: f64 = analytic
        .iter()
        .zip(numeric)
        .map(|(a, n)| (a - n).powi(2))
        .sum::<f64>()
        .sqrt();
    let sum: f64 = analytic
        .iter()
        .zip(numeric)
        .map(|(a, n)| (a + n).powi(2))
        .sum::<f64>()
        .sqrt();
    diff / sum.max(1e-12)
}

/// Compares parameter gradients of `module` (filled by `backward` after zeroing) with central differences
/// of `loss`, on `per_tensor` random entries of every tensor.
fn check_params<M: Module>(
    what: &str,
    module: &mut M,
    loss: &dyn Fn(&mut M) -> f32,
    backward: &dyn Fn(&mut M),
    per_tensor: usize,
    seed: u64,
) {
    module.zero_grad();
    backward(module);
    let mut picks: Vec<(usize, usize, f64)> = Vec::new();
    let mut r = rng(seed);
    let mut index = 0;
    module.visit("", &mut |_, p| {
        for _ in 0..per_tensor.min(p.value.len()) {
            let e = r.random_range(0..p.value.len());
            picks.push((index, e, p.grad[e] as f64));
        }
        index += 1;
    });
    let mut numeric = Vec::new();
    for &(tensor, entry, _) in &picks {
        let nudge = |module: &mut M, delta: f32| {
            let mut i = 0;
            module.visit("", &mut |_, p| {
                if i == tensor {
                    p.value[entry] += delta;
                }
                i += 1;
            });
        };
        nudge(module, STEP);
        let plus = loss(module) as f64;
        nudge(module, -2.0 * STEP);
        let minus = loss(module) as f64;
        nudge(module, STEP);
        numeric.push((plus - minus) / (2.0 * STEP as f64));
    }
    let analytic: Vec<f64> = picks.iter().map(|p| p.2).collect();
    let err = relative_error(&analytic, &numeric);
    assert!(
        err < TOLERANCE,
        "{what}: parameter gradients differ from finite differences, relative error {err:.4}\n analytic {analytic:?}\n numeric {numeric:?}"
    );
    assert!(
        analytic.iter().any(|a| a.abs() > 1e-6),
        "{what}: all sampled gradients are zero"
    );
}

/// Compares an input gradient with central differences of `loss` over `input`.
fn check_input(
    what: &str,
    input: &mut [f32],
    analytic: &[f32],
    loss: &dyn Fn(&[f32]) -> f32,
    samples: usize,
    seed: u64,
) {
    let mut r = rng(seed);
    let mut a = Vec::new();
    let mut n = Vec::new();
    for _ in 0..samples {
        let e = r.random_range(0..input.len());
        let original = input[e];
        input[e] = original + STEP;
        let plus = loss(input) as f64;
        input[e] = original - STEP;
        let minus = loss(input) as f64;
        input[e] = original;
        a.push(analytic[e] as f64);
        n.push((plus - minus) / (2.0 * STEP as f64));
    }
    let err = relative_error(&a, &n);
    assert!(
        err < TOLERANCE,
        "{what}: input gradient relative error {err:.4}\n analytic {a:?}\n numeric {n:?}"
    );
}

fn weighted_sum(out: &[f32], weights: &[f32]) -> f32 {
    out.iter().zip(weights).map(|(o, w)| o * w).sum()
}

#[test]
fn dense_layers_match_finite_differences() {
    for (i, activation) in [
        Activation::Identity,
        Activation::Swish,
        Activation::LeakyRelu,
    ]
    .into_iter()
    .enumerate()
    {
        let mut r = rng(i as u64);
        let mut layer = Dense::new(7, 5, activation, Init::KaimingNormal(1.0), &mut r);
        let rows = 4;
        let mut x = random_vec(rows * 7, &mut r);
        let weights = random_vec(rows * 5, &mut r);
        let loss = |layer: &Dense, x: &[f32]| {
            let mut cache = DenseCache::default();
            layer.forward(x, rows, &mut cache);
            weighted_sum(&cache.out, &weights)
        };
        let xc = x.clone();
        check_params(
            &format!("dense {activation:?}"),
            &mut layer,
            &|l| loss(l, &xc),
            &|l| {
                let mut cache = DenseCache::default();
                l.forward(&xc, rows, &mut cache);
                let mut g = weights.clone();
                l.backward(&xc, &cache, &mut g, None, false);
            },
            10,
            1,
        );
        let mut cache = DenseCache::default();
        layer.forward(&x, rows, &mut cache);
        let mut g = weights.clone();
        let mut dx = vec![0.0; rows * 7];
        layer.backward(&x.clone(), &cache, &mut g, Some(&mut dx), false);
        let probe = layer.clone();
        check_input(
            &format!("dense {activation:?} dx"),
            &mut x,
            &dx,
            &|x| loss(&probe, x),
            12,
            2,
        );
    }
}

#[test]
fn convolutions_match_finite_differences() {
    for (i, layout) in [ImageLayout::ChannelsFirst, ImageLayout::ChannelsLast]
        .into_iter()
        .enumerate()
    {
        let mut r = rng(10 + i as u64);
        let mut conv = Conv2d::new(3, 4, 4, 2, 10, layout, &mut r);
        let batch = 2;
        let mut x = random_vec(batch * conv.input_len(), &mut r);
        let weights = random_vec(batch * conv.output_len(), &mut r);
        let loss = |c: &Conv2d, x: &[f32]| {
            let mut cache = ConvCache::default();
            c.forward(x, batch, &mut cache);
            weighted_sum(&cache.out, &weights)
        };
        let xc = x.clone();
        check_params(
            &format!("conv {layout:?}"),
            &mut conv,
            &|c| loss(c, &xc),
            &|c| {
                let mut cache = ConvCache::default();
                c.forward(&xc, batch, &mut cache);
                let mut g = weights.clone();
                c.backward(&mut cache, &mut g, None);
            },
            12,
            3,
        );
        let mut cache = ConvCache::default();
        conv.forward(&x, batch, &mut cache);
        let mut g = weights.clone();
        let mut dx = Vec::new();
        conv.backward(&mut cache, &mut g, Some(&mut dx));
        let probe = conv.clone();
        check_input(
            &format!("conv {layout:?} dx"),
            &mut x,
            &dx,
            &|x| loss(&probe, x),
            16,
            4,
        );
    }
}

#[test]
fn conv_output_sizes_follow_ml_agents() {
    // `simple` at 20x20 gives 20 -> 4 -> 1 (flatten 32); at 30x30 it gives 30 -> 6 -> 2 (flatten 128).
    let mut r = rng(0);
    let perception = VisualEncoder::new(4, 20, &mut r);
    assert_eq!(
        (
            perception.conv1.out_side,
            perception.conv2.out_side,
            perception.dense.inputs
        ),
        (4, 1, 32)
    );
    let communication = VisualEncoder::new(3, 30, &mut r);
    assert_eq!(
        (
            communication.conv1.out_side,
            communication.conv2.out_side,
            communication.dense.inputs
        ),
        (6, 2, 128)
    );
}

#[test]
fn layer_norm_matches_finite_differences() {
    let mut r = rng(20);
    let width = 6;
    let mut x = random_vec(3 * width, &mut r);
    let weights = random_vec(3 * width, &mut r);
    let loss = |x: &[f32]| {
        let (mut y, mut inv) = (Vec::new(), Vec::new());
        layer_norm(x, width, &mut y, &mut inv);
        weighted_sum(&y, &weights)
    };
    let (mut y, mut inv) = (Vec::new(), Vec::new());
    layer_norm(&x, width, &mut y, &mut inv);
    let mut dx = vec![0.0; x.len()];
    layer_norm_backward(&y, &inv, &weights, width, &mut dx);
    check_input("layer norm", &mut x, &dx, &loss, 12, 21);
}

#[test]
fn attention_matches_finite_differences_with_a_masked_entity() {
    let mut r = rng(30);
    let width = 8;
    let mut attention = ResidualSelfAttention::new(width, &mut r);
    // Larger weights than the init so that the attention is far from uniform.
    attention.visit("", &mut |_, p| p.value.iter_mut().for_each(|v| *v *= 20.0));
    let (sets, entities) = (2, 3);
    let mask = vec![0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    let mut x = random_vec(sets * entities * width, &mut r);
    for v in &mut x[2 * width..3 * width] {
        *v = 0.0;
    }
    let weights = random_vec(sets * width, &mut r);
    let loss = |a: &ResidualSelfAttention, x: &[f32]| {
        let mut cache = AttentionCache::default();
        a.forward(x, &mask, sets, entities, &mut cache);
        weighted_sum(&cache.pooled, &weights)
    };
    let xc = x.clone();
    check_params(
        "attention",
        &mut attention,
        &|a| loss(a, &xc),
        &|a| {
            let mut cache = AttentionCache::default();
            a.forward(&xc, &mask, sets, entities, &mut cache);
            let mut dx = Vec::new();
            a.backward(&cache, &weights, &mut dx);
        },
        10,
        31,
    );
    let mut cache = AttentionCache::default();
    attention.forward(&x, &mask, sets, entities, &mut cache);
    let mut dx = Vec::new();
    attention.backward(&cache, &weights, &mut dx);
    assert!(
        dx[2 * width..3 * width].iter().all(|&d| d == 0.0),
        "a masked entity gets no gradient"
    );
    let probe = attention.clone();
    check_input("attention dx", &mut x, &dx, &|x| loss(&probe, x), 16, 32);
}

#[test]
fn gaussian_log_prob_and_entropy_gradients() {
    for &(a, mu, ls) in &[
        (0.3f32, -0.2f32, 0.1f32),
        (1.5, 0.4, -0.7),
        (-2.0, 1.0, 0.5),
    ] {
        let (dmu, dls) = gaussian_log_prob_grad(a, mu, ls);
        let h = 1e-3;
        let nmu = (gaussian_log_prob(a, mu + h, ls) - gaussian_log_prob(a, mu - h, ls)) / (2.0 * h);
        let nls = (gaussian_log_prob(a, mu, ls + h) - gaussian_log_prob(a, mu, ls - h)) / (2.0 * h);
        assert!(
            (dmu - nmu).abs() < 1e-2 * (1.0 + nmu.abs()),
            "d mu {dmu} vs {nmu}"
        );
        assert!(
            (dls - nls).abs() < 1e-2 * (1.0 + nls.abs()),
            "d log std {dls} vs {nls}"
        );
        let (_, dh) = gaussian_entropy(ls);
        let nh = (gaussian_entropy(ls + h).0 - gaussian_entropy(ls - h).0) / (2.0 * h);
        assert!((dh - nh).abs() < 1e-2, "entropy {dh} vs {nh}");
    }
    // log σ = 0: entropy of a unit Gaussian, 0.5 ln(2πe) ≈ 1.4189.
    assert!((gaussian_entropy(0.0).0 - 1.4189).abs() < 1e-3);
}

/// Random observations that look like the world's: a zero-range vector and sparse binary images.
fn random_obs(role: Role, rows: usize, r: &mut ChaCha8Rng) -> Vec<f32> {
    let len = ObservationLayout::for_role(role).len();
    (0..rows * len)
        .map(|i| {
            if i % len < 8 {
                r.random_range(-1.0f32..1.0)
            } else if r.random_bool(0.3) {
                1.0
            } else {
                0.0
            }
        })
        .collect()
}

#[test]
fn actor_matches_finite_differences() {
    let mut r = rng(40);
    let mut actor = Actor::new(Role::Station, &mut r);
    let rows = 3;
    let obs = random_obs(Role::Station, rows, &mut r);
    let weights = random_vec(rows * ACTIONS, &mut r);
    check_params(
        "actor",
        &mut actor,
        &|a| {
            let mut cache = ActorCache::default();
            a.forward(&obs, rows, &mut cache);
            weighted_sum(&cache.mean.out, &weights)
        },
        &|a| {
            let mut cache = ActorCache::default();
            a.forward(&obs, rows, &mut cache);
            let mut g = weights.clone();
            a.backward(&mut cache, &mut g);
        },
        3,
        41,
    );
}

struct TeamData {
    team_steps: usize,
    workers: usize,
    stations: usize,
    obs: [Vec<f32>; 2],
    actions: Vec<f32>,
    absent: Vec<f32>,
}

impl TeamData {
    fn random(team_steps: usize, workers: usize, stations: usize, r: &mut ChaCha8Rng) -> TeamData {
        let slots = workers + stations;
        TeamData {
            team_steps,
            workers,
            stations,
            obs: [
                random_obs(Role::Worker, team_steps * workers, r),
                random_obs(Role::Station, team_steps * stations, r),
            ],
            actions: random_vec(team_steps * slots * ACTIONS, r),
            absent: vec![0.0; team_steps * slots],
        }
    }
    fn batch(&self) -> TeamBatch<'_> {
        TeamBatch {
            team_steps: self.team_steps,
            workers: self.workers,
            stations: self.stations,
            obs: [&self.obs[0], &self.obs[1]],
            actions: &self.actions,
            absent: &self.absent,
        }
    }
}

fn critic_out(critic: &Critic, data: &TeamData) -> (Vec<f32>, Vec<f32>) {
    let mut cache = CriticCache::default();
    critic.forward(&data.batch(), &mut cache);
    (
        critic.values(&cache).to_vec(),
        critic.baselines(&cache).to_vec(),
    )
}

#[test]
fn critic_matches_finite_differences_with_an_absent_agent() {
    let mut r = rng(50);
    let mut critic = Critic::new(&mut r);
    // Scale the embeddings up from their tiny init so every part carries a measurable gradient.
    critic.visit("", &mut |name, p| {
        if !name.contains("encoder") {
            p.value.iter_mut().for_each(|v| *v *= 8.0)
        }
    });
    let mut data = TeamData::random(2, 2, 1, &mut r);
    data.absent[1] = 1.0; // the second worker of team 0 is gone
    critic.observe_team_sizes(&[0.0, 0.0, 0.0], 3);
    let wv = random_vec(2 * STREAMS, &mut r);
    let wb = random_vec(2 * 3 * STREAMS, &mut r);
    check_params(
        "critic",
        &mut critic,
        &|c| {
            let (v, b) = critic_out(c, &data);
            weighted_sum(&v, &wv) + weighted_sum(&b, &wb)
        },
        &|c| {
            let mut cache = CriticCache::default();
            c.forward(&data.batch(), &mut cache);
            c.backward(&mut cache, &wv, &wb, 2);
        },
        3,
        51,
    );
}

#[test]
fn critic_is_invariant_to_groupmate_order_and_padding() {
    let mut r = rng(60);
    let mut critic = Critic::new(&mut r);
    critic.visit("", &mut |name, p| {
        if !name.contains("encoder") {
            p.value.iter_mut().for_each(|v| *v *= 8.0)
        }
    });
    critic.max_agents = 3.0;
    let data = TeamData::random(1, 2, 1, &mut r);
    let (v, b) = critic_out(&critic, &data);
    // Swap the two workers.
    let len = ObservationLayout::for_role(Role::Worker).len();
    let mut swapped = TeamData {
        obs: data.obs.clone(),
        actions: data.actions.clone(),
        absent: data.absent.clone(),
        ..data
    };
    let (w0, w1) = swapped.obs[0].split_at_mut(len);
    w0.swap_with_slice(w1);
    swapped.actions.swap(0, 2);
    swapped.actions.swap(1, 3);
    let (vs, bs) = critic_out(&critic, &swapped);
    for k in 0..STREAMS {
        assert!(
            (v[k] - vs[k]).abs() < 1e-5,
            "value changes with the order: {} vs {}",
            v[k],
            vs[k]
        );
        assert!(
            (b[k] - bs[STREAMS + k]).abs() < 1e-5,
            "baseline follows its agent"
        );
        assert!((b[STREAMS + k] - bs[k]).abs() < 1e-5);
        assert!((b[2 * STREAMS + k] - bs[2 * STREAMS + k]).abs() < 1e-5);
    }
    // An extra absent worker slot (with garbage in it) changes nothing for the present agents.
    let mut padded_obs = data.obs[0].clone();
    padded_obs.extend(random_obs(Role::Worker, 1, &mut r));
    let padded = TeamData {
        team_steps: 1,
        workers: 3,
        stations: 1,
        obs: [padded_obs, data.obs[1].clone()],
        actions: [&data.actions[..4], &[7.0, -7.0], &data.actions[4..]].concat(),
        absent: vec![0.0, 0.0, 1.0, 0.0],
    };
    let (vp, bp) = critic_out(&critic, &padded);
    for k in 0..STREAMS {
        assert!(
            (v[k] - vp[k]).abs() < 1e-5,
            "value changes with padding: {} vs {}",
            v[k],
            vp[k]
        );
        assert!((b[k] - bp[k]).abs() < 1e-5);
        assert!((b[STREAMS + k] - bp[STREAMS + k]).abs() < 1e-5);
        assert!(
            (b[2 * STREAMS + k] - bp[3 * STREAMS + k]).abs() < 1e-5,
            "station baseline"
        );
    }
    // But removing an agent does change the value (the set and n̂ change).
    let mut fewer = TeamData {
        obs: data.obs.clone(),
        actions: data.actions.clone(),
        absent: data.absent.clone(),
        ..data
    };
    fewer.absent[1] = 1.0;
    let (vf, _) = critic_out(&critic, &fewer);
    assert!((v[0] - vf[0]).abs() > 1e-6, "an absent agent must matter");
}

#[test]
fn normalized_agent_count_tracks_the_running_maximum() {
    let mut critic = Critic::new(&mut rng(0));
    assert_eq!(critic.max_agents, 1.0);
    critic.observe_team_sizes(&[0.0, 0.0, 1.0, 0.0, 0.0, 0.0], 3); // teams of 2 and 3
    assert_eq!(critic.max_agents, 3.0);
    critic.observe_team_sizes(&[0.0, 1.0, 1.0], 3); // smaller teams never shrink it
    assert_eq!(critic.max_agents, 3.0);
    assert_eq!(critic.normalized_count(3.0), 1.0);
    assert!((critic.normalized_count(2.0) - (2.0 * 2.0 / 3.0 - 1.0)).abs() < 1e-6);
}

#[test]
fn curiosity_matches_finite_differences() {
    let mut r = rng(70);
    let mut icm = Curiosity::new(Role::Worker, &mut r);
    let rows = 3;
    let obs = random_obs(Role::Worker, rows, &mut r);
    let next = random_obs(Role::Worker, rows, &mut r);
    let actions = random_vec(rows * ACTIONS, &mut r);
    let loss = |m: &mut Curiosity| {
        let mut cache = CuriosityCache::default();
        m.forward(&obs, &next, &actions, rows, &mut cache);
        // backward reports the loss; evaluate it on a throwaway copy so no gradient leaks into `m`.
        let mut copy = m.clone();
        copy.backward(&mut cache, &actions).total
    };
    check_params(
        "curiosity",
        &mut icm,
        &loss,
        &|m| {
            let mut cache = CuriosityCache::default();
            m.forward(&obs, &next, &actions, rows, &mut cache);
            m.backward(&mut cache, &actions);
        },
        3,
        71,
    );
    // The intrinsic reward is the forward model's error.
    let mut cache = CuriosityCache::default();
    icm.forward(&obs, &next, &actions, rows, &mut cache);
    let mut errors = Vec::new();
    icm.prediction_errors(&cache, &mut errors);
    let mut copy = icm.clone();
    let l = copy.backward(&mut cache, &actions);
    let mean = errors.iter().sum::<f32>() / rows as f32;
    assert!(
        (mean - l.forward).abs() < 1e-4 * (1.0 + mean),
        "forward loss is the mean prediction error"
    );
}

/// A small buffer of team steps for the POCA objective, with old log-probs, values and baselines near the
/// current networks' so the clipped terms are in play without sitting on their kinks.
fn poca_buffer(
    nets: &mut Networks,
    team: Team,
    team_steps: usize,
    r: &mut ChaCha8Rng,
) -> UpdateBuffer {
    let slots = team.slots();
    let mut buffer = UpdateBuffer {
        team_steps,
        obs: [
            random_obs(Role::Worker, team_steps * team.workers, r),
            random_obs(Role::Station, team_steps * team.stations, r),
        ],
        next_obs: [
            random_obs(Role::Worker, team_steps * team.workers, r),
            random_obs(Role::Station, team_steps * team.stations, r),
        ],
        actions: random_vec(team_steps * slots * ACTIONS, r),
        log_probs: Vec::new(),
        returns: random_vec(team_steps * slots * STREAMS, r),
        old_values: Vec::new(),
        old_baselines: Vec::new(),
        advantages: random_vec(team_steps * slots, r),
        expert: random_vec(team_steps * slots * ACTIONS, r),
        acting: Vec::new(),
    };
    let (v, b) = critic_in_batches(&nets.critic, team, &buffer.obs, &buffer.actions, team_steps);
    buffer.old_values = v
        .iter()
        .map(|x| x + r.random_range(-0.05f32..0.05))
        .collect();
    buffer.old_baselines = b
        .iter()
        .map(|x| x + r.random_range(-0.05f32..0.05))
        .collect();
    buffer.log_probs = vec![0.0; team_steps * slots * ACTIONS];
    for role in Role::ALL {
        let count = team.count(role);
        let mut cache = ActorCache::default();
        let actor = &nets.actors[role.index()];
        actor.forward(&buffer.obs[role.index()], team_steps * count, &mut cache);
        for row in 0..team_steps * count {
            let (g, k) = (row / count, row % count);
            let s = g * slots + team.slot(role, k);
            for a in 0..ACTIONS {
                let lp = gaussian_log_prob(
                    buffer.actions[s * ACTIONS + a],
                    cache.mean.out[row * ACTIONS + a],
                    actor.head.log_std.value[a],
                );
                buffer.log_probs[s * ACTIONS + a] = lp + r.random_range(-0.05f32..0.05);
            }
        }
    }
    buffer
}

#[test]
fn poca_objective_matches_finite_differences() {
    let mut r = rng(80);
    let mut nets = Networks::new(81);
    let team = Team {
        workers: 2,
        stations: 1,
        observation: Default::default(),
    };
    nets.critic.observe_team_sizes(&[0.0; 3], 3);
    let team_steps = 3;
    let buffer = poca_buffer(&mut nets, team, team_steps, &mut r);
    let settings = StepSettings {
        epsilon: 0.2,
        beta: 5e-3,
        streams: STREAMS,
        total_samples: team_steps * 3,
        use_curiosity: false,
        // The imitation term's gradient is checked with the rest.
        imitation: 0.5,
        imitating: [true, true],
    };
    let objective = |n: &mut Networks| {
        let mut copy = n.clone();
        let l = minibatch_gradients(
            &mut copy,
            team,
            &buffer,
            settings,
            &mut Workspace::default(),
        );
        l.policy + VALUE_LOSS_WEIGHT * (l.value + BASELINE_LOSS_WEIGHT * l.baseline)
            - settings.beta * l.entropy
            + l.imitation
    };
    // Check actors and critic, one module at a time, through the combined objective.
    for which in 0..3 {
        struct Part<'a>(&'a mut Networks, usize);
        impl Module for Part<'_> {
            fn visit(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
                match self.1 {
                    0 => self.0.actors[0].visit(prefix, f),
                    1 => self.0.actors[1].visit(prefix, f),
                    _ => self.0.critic.visit(prefix, f),
                }
            }
        }
        nets.zero_grad();
        let mut part = Part(&mut nets, which);
        check_params(
            &format!("POCA objective, module {which}"),
            &mut part,
            &|p| objective(p.0),
            &|p| {
                p.0.zero_grad();
                minibatch_gradients(p.0, team, &buffer, settings, &mut Workspace::default());
            },
            2,
            82 + which as u64,
        );
    }
}

#[test]
fn data_parallel_halves_give_the_full_batch_gradient() {
    let mut r = rng(90);
    let mut nets = Networks::new(91);
    let team = Team {
        workers: 1,
        stations: 1,
        observation: Default::default(),
    };
    nets.critic.observe_team_sizes(&[0.0; 2], 2);
    let buffer = poca_buffer(&mut nets, team, 4, &mut r);
    let settings = StepSettings {
        epsilon: 0.2,
        beta: 5e-3,
        streams: 2,
        total_samples: 8,
        use_curiosity: true,
        imitation: 0.3,
        imitating: [true, true],
    };
    let mut whole = nets.clone();
    minibatch_gradients(
        &mut whole,
        team,
        &buffer,
        settings,
        &mut Workspace::default(),
    );
    let mut halves = nets.clone();
    let mut twin = nets.clone();
    minibatch_gradients(
        &mut halves,
        team,
        &gather(&buffer, team, &[0, 1]),
        settings,
        &mut Workspace::default(),
    );
    minibatch_gradients(
        &mut twin,
        team,
        &gather(&buffer, team, &[2, 3]),
        settings,
        &mut Workspace::default(),
    );
    add_gradients(&mut halves, &mut twin);
    let (mut a, mut b) = (Vec::new(), Vec::new());
    whole.visit("", &mut |_, p| a.extend(p.grad.iter().map(|&g| g as f64)));
    halves.visit("", &mut |_, p| b.extend(p.grad.iter().map(|&g| g as f64)));
    assert!(
        relative_error(&a, &b) < 1e-4,
        "halves {}",
        relative_error(&a, &b)
    );
}

#[test]
fn centralized_ppo_network_matches_finite_differences() {
    use tender_trainer::central::{CentralCache, CentralNet, GLOBAL_CHANNELS, GLOBAL_SIDE};
    let mut r = rng(100);
    let agents = 3;
    let mut net = CentralNet::new(agents, agents * ACTIONS, Init::KaimingNormal(1.0), &mut r);
    let rows = 2;
    let images: Vec<f32> = (0..rows * GLOBAL_CHANNELS * GLOBAL_SIDE * GLOBAL_SIDE)
        .map(|_| if r.random_bool(0.2) { 1.0 } else { 0.0 })
        .collect();
    let vectors = random_vec(rows * agents * 8, &mut r);
    let weights = random_vec(rows * agents * ACTIONS, &mut r);
    check_params(
        "central policy",
        &mut net,
        &|n| {
            let mut cache = CentralCache::default();
            n.forward(&images, &vectors, rows, &mut cache);
            weighted_sum(&cache.out.out, &weights)
        },
        &|n| {
            let mut cache = CentralCache::default();
            n.forward(&images, &vectors, rows, &mut cache);
            let mut g = weights.clone();
            n.backward(&mut cache, &mut g);
        },
        3,
        101,
    );
}

/// The set-up of the imitation tests: networks and a labelled buffer of 3 team steps (2 workers, 1 station).
fn imitation_setup(seed: u64) -> (Networks, Team, UpdateBuffer) {
    let mut r = rng(seed);
    let mut nets = Networks::new(seed + 1);
    let team = Team {
        workers: 2,
        stations: 1,
        observation: Default::default(),
    };
    nets.critic.observe_team_sizes(&[0.0; 3], 3);
    let buffer = poca_buffer(&mut nets, team, 3, &mut r);
    (nets, team, buffer)
}

/// Each actor's gradient of the POCA objective with the imitation term at `imitation` for the roles in
/// `imitating`, and the term's value.
fn imitation_gradients(
    nets: &Networks,
    team: Team,
    buffer: &UpdateBuffer,
    imitation: f32,
    imitating: [bool; 2],
) -> ([Vec<f32>; 2], f32) {
    let settings = StepSettings {
        epsilon: 0.2,
        beta: 5e-3,
        streams: STREAMS,
        total_samples: 9,
        use_curiosity: false,
        imitation,
        imitating,
    };
    let mut copy = nets.clone();
    copy.zero_grad();
    let report = minibatch_gradients(&mut copy, team, buffer, settings, &mut Workspace::default());
    let mut grads = [Vec::new(), Vec::new()];
    for (g, actor) in grads.iter_mut().zip(copy.actors.iter_mut()) {
        actor.visit("", &mut |_, p| g.extend_from_slice(&p.grad));
    }
    (grads, report.imitation)
}

#[test]
fn imitation_reaches_only_the_roles_it_names() {
    let (nets, team, buffer) = imitation_setup(95);
    let (none, _) = imitation_gradients(&nets, team, &buffer, 0.0, [true, true]);
    let (stations, _) = imitation_gradients(&nets, team, &buffer, 2.0, [false, true]);
    assert_eq!(stations[0], none[0], "the workers' actor does not imitate");
    assert_ne!(stations[1], none[1], "the stations' actor does");
}

#[test]
fn unlabelled_samples_add_nothing_to_imitation() {
    let (nets, team, mut buffer) = imitation_setup(97);
    let (none, _) = imitation_gradients(&nets, team, &buffer, 0.0, [true, true]);
    // No label for the workers (slots 0 and 1 of every team step): the expert said nothing about them.
    let slots = team.slots();
    for (i, label) in buffer.expert.iter_mut().enumerate() {
        if (i / ACTIONS) % slots < team.workers {
            *label = tender_trainer::expert::NO_LABEL;
        }
    }
    let (masked, imitation) = imitation_gradients(&nets, team, &buffer, 2.0, [true, true]);
    assert!(imitation.is_finite() && imitation > 0.0, "{imitation}");
    assert_eq!(masked[0], none[0], "unlabelled workers are not pulled");
    assert_ne!(masked[1], none[1], "the labelled station is");
}

#[test]
fn samples_the_mop_up_drove_leave_the_actor_alone() {
    let (nets, team, mut buffer) = imitation_setup(99);
    let slots = team.slots();
    // Worker 0 was the mop-up's at every team step (`Hyperparameters::mop_up_seconds`).
    buffer.acting = (0..buffer.team_steps * slots)
        .map(|i| if i % slots == 0 { 0.0 } else { 1.0 })
        .collect();
    let (masked, _) = imitation_gradients(&nets, team, &buffer, 2.0, [true, true]);
    // Whatever those samples say (advantage, action, log-prob, label), the actors' gradients stay.
    let mut changed = buffer.clone();
    for g in 0..changed.team_steps {
        let sample = g * slots;
        changed.advantages[sample] += 3.0;
        for a in 0..ACTIONS {
            changed.actions[sample * ACTIONS + a] -= 0.7;
            changed.log_probs[sample * ACTIONS + a] += 0.4;
            changed.expert[sample * ACTIONS + a] += 1.5;
        }
    }
    let (again, _) = imitation_gradients(&nets, team, &changed, 2.0, [true, true]);
    assert_eq!(again, masked, "masked samples add nothing to either actor");
    // Without the mask the same change moves the workers' actor: the test can fail.
    changed.acting.clear();
    buffer.acting.clear();
    let (plain, _) = imitation_gradients(&nets, team, &buffer, 2.0, [true, true]);
    let (moved, _) = imitation_gradients(&nets, team, &changed, 2.0, [true, true]);
    assert_ne!(moved[0], plain[0]);
    assert_ne!(plain[0], masked[0], "the mask removed worker 0's samples");
    assert_eq!(plain[1], masked[1], "the station's samples are untouched");
}
