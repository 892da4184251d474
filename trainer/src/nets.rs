//! The networks of MA-POCA with curiosity, built from [`crate::nn`]: the per-role actor, the centralized
//! attention critic with its counterfactual baseline, and the curiosity module (ICM). Shapes follow ML-Agents'
//! PyTorch networks (`ml-agents/mlagents/trainers/torch_entities/networks.py`, `encoders.py`,
//! `components/reward_providers/curiosity_reward_provider.py`) with its defaults: `hidden_units` 128,
//! `num_layers` 2, `vis_encode_type` simple.

use rand_chacha::ChaCha8Rng;
use tender_world::{
    COMMUNICATION_SIZE, ObservationLayout, ObservationOptions, PERCEPTION_SIZE, Role,
    ZERO_RANGE_LEN,
};

use crate::nn::*;

/// `hidden_units` (ML-Agents' default; `docs/algorithms.md` §2.3).
pub const HIDDEN: usize = 128;
/// Continuous action size: (linear, angular).
pub const ACTIONS: usize = 2;
/// Width of the ICM's forward and inverse hidden layers (`docs/algorithms.md` §3).
pub const CURIOSITY_HIDDEN: usize = 256;
/// Reward streams of the critic: extrinsic and curiosity.
pub const STREAMS: usize = 2;
/// Dense layers of the `simple` visual encoder use Kaiming normal times this gain (`docs/algorithms.md` §2.3).
const VISUAL_DENSE_GAIN: f32 = 1.41;

// ---------------------------------------------------------------------------------------------------------

/// ML-Agents' `simple` encoder: Conv(C→16, k8, s4) LReLU → Conv(16→32, k4, s2) LReLU → Dense(→h) LReLU.
#[derive(Clone, Debug)]
pub struct VisualEncoder {
    pub conv1: Conv2d,
    pub conv2: Conv2d,
    pub dense: Dense,
}

#[derive(Clone, Debug, Default)]
pub struct VisualCache {
    dflat: Vec<f32>,
    dconv1: Vec<f32>,
    pub conv1: ConvCache,
    pub conv2: ConvCache,
    pub dense: DenseCache,
}

impl VisualEncoder {
    pub fn new(channels: usize, side: usize, rng: &mut ChaCha8Rng) -> VisualEncoder {
        let conv1 = Conv2d::new(channels, 16, 8, 4, side, ImageLayout::ChannelsFirst, rng);
        let conv2 = Conv2d::new(16, 32, 4, 2, conv1.out_side, ImageLayout::ChannelsLast, rng);
        let flat = conv2.output_len();
        let dense = Dense::new(
            flat,
            HIDDEN,
            Activation::LeakyRelu,
            Init::KaimingNormal(VISUAL_DENSE_GAIN),
            rng,
        );
        VisualEncoder {
            conv1,
            conv2,
            dense,
        }
    }
    pub fn forward(&self, images: &[f32], batch: usize, cache: &mut VisualCache) {
        self.forward_strided(images, batch, self.conv1.input_len(), 0, cache);
    }
    /// [`VisualEncoder::forward`] on images at `x[b * stride + offset..]` (inside whole observation rows).
    pub fn forward_strided(
        &self,
        x: &[f32],
        batch: usize,
        stride: usize,
        offset: usize,
        cache: &mut VisualCache,
    ) {
        self.conv1
            .forward_strided(x, batch, stride, offset, &mut cache.conv1);
        self.conv2
            .forward(&cache.conv1.out, batch, &mut cache.conv2);
        self.dense
            .forward(&cache.conv2.out, batch, &mut cache.dense);
    }
    /// `grad` is d out `(batch, HIDDEN)`; the images get no gradient.
    pub fn backward(&mut self, cache: &mut VisualCache, grad: &mut [f32]) {
        let mut dflat = std::mem::take(&mut cache.dflat);
        fit(&mut dflat, cache.conv2.out.len());
        self.dense.backward(
            &cache.conv2.out,
            &cache.dense,
            grad,
            Some(&mut dflat),
            false,
        );
        let mut dconv1 = std::mem::take(&mut cache.dconv1);
        self.conv2
            .backward(&mut cache.conv2, &mut dflat, Some(&mut dconv1));
        self.conv1.backward(&mut cache.conv1, &mut dconv1, None);
        cache.dflat = dflat;
        cache.dconv1 = dconv1;
    }
}

impl Module for VisualEncoder {
    fn visit(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.conv1.visit(&format!("{prefix}.conv1"), f);
        self.conv2.visit(&format!("{prefix}.conv2"), f);
        self.dense.visit(&format!("{prefix}.dense"), f);
    }
}

/// One role's observation encoder: the zero-range vector as is, both images through `simple` encoders.
#[derive(Clone, Debug)]
pub struct ObsEncoder {
    pub layout: ObservationLayout,
    pub perception: VisualEncoder,
    pub communication: VisualEncoder,
}

#[derive(Clone, Debug, Default)]
pub struct ObsCache {
    pub batch: usize,
    perception_in: Vec<f32>,
    communication_in: Vec<f32>,
    perception: VisualCache,
    communication: VisualCache,
    /// `(batch, width)`: zero-range ‖ perception code ‖ communication code.
    pub out: Vec<f32>,
}

impl ObsEncoder {
    pub fn new(layout: ObservationLayout, rng: &mut ChaCha8Rng) -> ObsEncoder {
        ObsEncoder {
            layout,
            perception: VisualEncoder::new(layout.perception_channels, PERCEPTION_SIZE, rng),
            communication: VisualEncoder::new(
                layout.communication_channels,
                COMMUNICATION_SIZE,
                rng,
            ),
        }
    }
    /// `E = 8 + 2h`.
    pub const fn width() -> usize {
        ZERO_RANGE_LEN + 2 * HIDDEN
    }
    /// `obs` is `(batch, layout.len())`. Rows whose `absent` entry is 1 are read as zeros.
    pub fn forward(&self, obs: &[f32], batch: usize, absent: Option<&[f32]>, cache: &mut ObsCache) {
        let len = self.layout.len();
        assert_eq!(obs.len(), batch * len);
        let (p_off, p_len) = (
            self.layout.perception_offset(),
            self.layout.perception_len(),
        );
        let (c_off, c_len) = (
            self.layout.communication_offset(),
            self.layout.communication_len(),
        );
        cache.batch = batch;
        let width = Self::width();
        fit(&mut cache.out, batch * width);
        let any_absent = absent.is_some_and(|m| m.iter().any(|&v| v != 0.0));
        if any_absent {
            // Absent rows must read as zeros: copy the images out, zero-filling those rows.
            fit(&mut cache.perception_in, batch * p_len);
            fit(&mut cache.communication_in, batch * c_len);
            for b in 0..batch {
                let row = &obs[b * len..(b + 1) * len];
                let gone = absent.is_some_and(|m| m[b] != 0.0);
                let p = &mut cache.perception_in[b * p_len..(b + 1) * p_len];
                let c = &mut cache.communication_in[b * c_len..(b + 1) * c_len];
                let z = &mut cache.out[b * width..b * width + ZERO_RANGE_LEN];
                if gone {
                    p.fill(0.0);
                    c.fill(0.0);
                    z.fill(0.0);
                } else {
                    p.copy_from_slice(&row[p_off..p_off + p_len]);
                    c.copy_from_slice(&row[c_off..c_off + c_len]);
                    z.copy_from_slice(&row[..ZERO_RANGE_LEN]);
                }
            }
            self.perception
                .forward(&cache.perception_in, batch, &mut cache.perception);
            self.communication
                .forward(&cache.communication_in, batch, &mut cache.communication);
        } else {
            // Read both images in place from the observation rows.
            for b in 0..batch {
                cache.out[b * width..b * width + ZERO_RANGE_LEN]
                    .copy_from_slice(&obs[b * len..b * len + ZERO_RANGE_LEN]);
            }
            self.perception
                .forward_strided(obs, batch, len, p_off, &mut cache.perception);
            self.communication
                .forward_strided(obs, batch, len, c_off, &mut cache.communication);
        }
        for b in 0..batch {
            let out = &mut cache.out[b * width..(b + 1) * width];
            out[ZERO_RANGE_LEN..ZERO_RANGE_LEN + HIDDEN]
                .copy_from_slice(&cache.perception.dense.out[b * HIDDEN..(b + 1) * HIDDEN]);
            out[ZERO_RANGE_LEN + HIDDEN..]
                .copy_from_slice(&cache.communication.dense.out[b * HIDDEN..(b + 1) * HIDDEN]);
        }
    }
    /// `grad` is d out `(batch, width)`.
    pub fn backward(&mut self, cache: &mut ObsCache, grad: &[f32]) {
        let width = Self::width();
        let batch = cache.batch;
        let mut dp = vec![0.0; batch * HIDDEN];
        let mut dc = vec![0.0; batch * HIDDEN];
        for b in 0..batch {
            let g = &grad[b * width..(b + 1) * width];
            dp[b * HIDDEN..(b + 1) * HIDDEN]
                .copy_from_slice(&g[ZERO_RANGE_LEN..ZERO_RANGE_LEN + HIDDEN]);
            dc[b * HIDDEN..(b + 1) * HIDDEN].copy_from_slice(&g[ZERO_RANGE_LEN + HIDDEN..]);
        }
        self.perception.backward(&mut cache.perception, &mut dp);
        self.communication
            .backward(&mut cache.communication, &mut dc);
    }
}

impl Module for ObsEncoder {
    fn visit(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.perception.visit(&format!("{prefix}.perception"), f);
        self.communication
            .visit(&format!("{prefix}.communication"), f);
    }
}

// ---------------------------------------------------------------------------------------------------------

/// The decentralized actor of one role: encoder → 2 × (Dense h, Swish) → diagonal Gaussian (`docs/algorithms.md` §2.3, §2.8).
#[derive(Clone, Debug)]
pub struct Actor {
    pub role: Role,
    pub encoder: ObsEncoder,
    pub hidden1: Dense,
    pub hidden2: Dense,
    pub head: GaussianHead,
}

#[derive(Clone, Debug, Default)]
pub struct ActorCache {
    pub encoder: ObsCache,
    pub hidden1: DenseCache,
    pub hidden2: DenseCache,
    /// `(batch, ACTIONS)`: the Gaussian means.
    pub mean: DenseCache,
}

impl Actor {
    /// An actor for the paper's observation.
    pub fn new(role: Role, rng: &mut ChaCha8Rng) -> Actor {
        Actor::observing(role, ObservationOptions::default(), rng)
    }
    /// An actor for the observation with `options`.
    pub fn observing(role: Role, options: ObservationOptions, rng: &mut ChaCha8Rng) -> Actor {
        let width = ObsEncoder::width();
        Actor {
            role,
            encoder: ObsEncoder::new(ObservationLayout::with(role, options), rng),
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
            head: GaussianHead::new(HIDDEN, ACTIONS, rng),
        }
    }
    /// Computes the action means of `batch` observations into `cache.mean.out`.
    pub fn forward(&self, obs: &[f32], batch: usize, cache: &mut ActorCache) {
        self.encoder.forward(obs, batch, None, &mut cache.encoder);
        self.hidden1
            .forward(&cache.encoder.out, batch, &mut cache.hidden1);
        self.hidden2
            .forward(&cache.hidden1.out, batch, &mut cache.hidden2);
        self.head
            .mean
            .forward(&cache.hidden2.out, batch, &mut cache.mean);
    }
    /// Back-propagates d mean `(batch, ACTIONS)` (log-std gradients go straight into `head.log_std.grad`).
    pub fn backward(&mut self, cache: &mut ActorCache, dmean: &mut [f32]) {
        let batch = cache.mean.rows;
        let mut dh2 = vec![0.0; batch * HIDDEN];
        self.head.mean.backward(
            &cache.hidden2.out,
            &cache.mean,
            dmean,
            Some(&mut dh2),
            false,
        );
        let mut dh1 = vec![0.0; batch * HIDDEN];
        self.hidden2.backward(
            &cache.hidden1.out,
            &cache.hidden2,
            &mut dh2,
            Some(&mut dh1),
            false,
        );
        let mut denc = vec![0.0; batch * ObsEncoder::width()];
        self.hidden1.backward(
            &cache.encoder.out,
            &cache.hidden1,
            &mut dh1,
            Some(&mut denc),
            false,
        );
        self.encoder.backward(&mut cache.encoder, &denc);
    }
    /// Deterministic environment actions: the Gaussian mean through `mapping`.
    pub fn act_deterministic(
        &self,
        obs: &[f32],
        batch: usize,
        mapping: ActionMapping,
        cache: &mut ActorCache,
        out: &mut [[f32; 2]],
    ) {
        self.forward(obs, batch, cache);
        for (a, mu) in out.iter_mut().zip(cache.mean.out.chunks_exact(ACTIONS)) {
            *a = [mapping.apply(mu[0]), mapping.apply(mu[1])];
        }
    }
}

/// How a raw Gaussian sample becomes the action the environment receives (in [-1, 1]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActionMapping {
    /// ML-Agents' convention (`clamp(raw, -3, 3) / 3`, its `ActionModel` clips continuous actions to ±3 and
    /// divides by 3): full speed needs a mean of 3, about three standard deviations from an untrained 0.
    Clamp3,
    /// `clamp(raw, -1, 1)`: full speed at a mean of 1, so an untrained policy already drives at full speed
    /// a third of the time (the choice of CleanRL's continuous PPO, which clips sampled actions to the bounds).
    Clip,
}

impl ActionMapping {
    /// The raw value nearest to 0 that [`ActionMapping::apply`] maps to `action` (clamped to the action
    /// range): the raw target of an environment action, e.g. an imitation expert's.
    #[inline]
    pub fn invert(self, action: f32) -> f32 {
        let action = action.clamp(-1.0, 1.0);
        match self {
            ActionMapping::Clamp3 => 3.0 * action,
            ActionMapping::Clip => action,
        }
    }

    #[inline]
    pub fn apply(self, raw: f32) -> f32 {
        match self {
            ActionMapping::Clamp3 => raw.clamp(-3.0, 3.0) / 3.0,
            ActionMapping::Clip => raw.clamp(-1.0, 1.0),
        }
    }
}

impl Module for Actor {
    fn visit(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.encoder.visit(&format!("{prefix}.encoder"), f);
        self.hidden1.visit(&format!("{prefix}.hidden1"), f);
        self.hidden2.visit(&format!("{prefix}.hidden2"), f);
        self.head.mean.visit(&format!("{prefix}.mean"), f);
        f(&format!("{prefix}.log_std"), &mut self.head.log_std);
    }
}

// ---------------------------------------------------------------------------------------------------------

/// A batch of team states for the critic. Slots are the team's workers then its stations; `absent` marks
/// slots of agents not (or no longer) in the team.
pub struct TeamBatch<'a> {
    pub team_steps: usize,
    pub workers: usize,
    pub stations: usize,
    /// `(team_steps · workers, worker obs len)` and `(team_steps · stations, station obs len)`.
    pub obs: [&'a [f32]; 2],
    /// `(team_steps · slots, ACTIONS)`: raw actions; absent slots 0.
    pub actions: &'a [f32],
    /// `(team_steps · slots)`: 1 for an absent slot.
    pub absent: &'a [f32],
}

impl TeamBatch<'_> {
    pub fn slots(&self) -> usize {
        self.workers + self.stations
    }
}

/// The centralized critic (`docs/algorithms.md` §2.3): per-role observation encoders shared by every agent of the role,
/// obs-only (g) and obs+action (f) entity embeddings, residual self-attention over the present agents, a
/// Swish trunk, the normalized agent count, and one value head per reward stream. One pass gives V(s) per
/// team; the other gives each agent's counterfactual baseline b_i(s, a^{−i}).
#[derive(Clone, Debug)]
pub struct Critic {
    pub encoders: [ObsEncoder; 2],
    pub obs_embedding: Dense,
    pub obs_action_embedding: Dense,
    pub attention: ResidualSelfAttention,
    pub trunk1: Dense,
    pub trunk2: Dense,
    pub heads: Dense,
    /// Running maximum of present agents (`docs/algorithms.md` §2.3); saved in checkpoints.
    pub max_agents: f32,
}

#[derive(Clone, Debug, Default)]
pub struct CriticCache {
    team_steps: usize,
    slots: usize,
    encoders: [ObsCache; 2],
    features: Vec<f32>,
    features_action: Vec<f32>,
    embedded_obs: DenseCache,
    embedded_obs_action: DenseCache,
    sets: Vec<f32>,
    set_mask: Vec<f32>,
    attention: AttentionCache,
    trunk1: DenseCache,
    trunk2: DenseCache,
    head_in: Vec<f32>,
    heads: DenseCache,
}

/// Entity features: encoder output ‖ role one-hot.
const FEATURES: usize = ObsEncoder::width() + 2;

impl Critic {
    /// A critic for the paper's observation.
    pub fn new(rng: &mut ChaCha8Rng) -> Critic {
        Critic::observing(ObservationOptions::default(), rng)
    }
    /// A critic for the observation with `options`.
    pub fn observing(options: ObservationOptions, rng: &mut ChaCha8Rng) -> Critic {
        let embed = Init::Normal((0.125 / HIDDEN as f32).sqrt());
        let trunk = Init::KaimingNormal((0.125 / HIDDEN as f32).sqrt());
        Critic {
            encoders: [
                ObsEncoder::new(ObservationLayout::with(Role::Worker, options), rng),
                ObsEncoder::new(ObservationLayout::with(Role::Station, options), rng),
            ],
            obs_embedding: Dense::new(FEATURES, HIDDEN, Activation::Swish, embed, rng),
            obs_action_embedding: Dense::new(
                FEATURES + ACTIONS,
                HIDDEN,
                Activation::Swish,
                embed,
                rng,
            ),
            attention: ResidualSelfAttention::new(HIDDEN, rng),
            trunk1: Dense::new(HIDDEN, HIDDEN, Activation::Swish, trunk, rng),
            trunk2: Dense::new(HIDDEN, HIDDEN, Activation::Swish, trunk, rng),
            heads: Dense::new(
                HIDDEN + 1,
                STREAMS,
                Activation::Identity,
                Init::XavierUniform,
                rng,
            ),
            max_agents: 1.0,
        }
    }

    /// Grows the saved maximum team size with the present agents of `batch`.
    pub fn observe_team_sizes(&mut self, absent: &[f32], slots: usize) {
        for team in absent.chunks_exact(slots) {
            let present = team.iter().filter(|&&m| m == 0.0).count() as f32;
            self.max_agents = self.max_agents.max(present);
        }
    }

    /// Normalized agent count `2 · n / n_max − 1`.
    pub fn normalized_count(&self, present: f32) -> f32 {
        2.0 * present / self.max_agents - 1.0
    }

    /// Values `(team_steps, STREAMS)` and baselines `(team_steps · slots, STREAMS)`, read from the cache afterwards
    /// with [`Critic::values`] and [`Critic::baselines`].
    pub fn forward(&self, batch: &TeamBatch, cache: &mut CriticCache) {
        let (team_steps, slots) = (batch.team_steps, batch.slots());
        cache.team_steps = team_steps;
        cache.slots = slots;
        let counts = [batch.workers, batch.stations];
        let enc_width = ObsEncoder::width();
        // Per-role encodings, absent rows zero-filled before any arithmetic (`docs/algorithms.md` §2.3).
        for role in Role::ALL {
            let r = role.index();
            let per = counts[r];
            let absent: Vec<f32> = (0..team_steps * per)
                .map(|i| {
                    batch.absent[(i / per.max(1)) * slots + r * batch.workers + i % per.max(1)]
                })
                .collect();
            self.encoders[r].forward(
                batch.obs[r],
                team_steps * per,
                Some(&absent),
                &mut cache.encoders[r],
            );
        }
        let rows = team_steps * slots;
        fit(&mut cache.features, rows * FEATURES);
        fit(&mut cache.features_action, rows * (FEATURES + ACTIONS));
        for g in 0..team_steps {
            for s in 0..slots {
                let (r, within) = if s < batch.workers {
                    (0, s)
                } else {
                    (1, s - batch.workers)
                };
                let row = g * slots + s;
                let enc =
                    &cache.encoders[r].out[(g * counts[r] + within) * enc_width..][..enc_width];
                let present = batch.absent[row] == 0.0;
                let feat = &mut cache.features[row * FEATURES..(row + 1) * FEATURES];
                if present {
                    feat[..enc_width].copy_from_slice(enc);
                    feat[enc_width] = if r == 0 { 1.0 } else { 0.0 };
                    feat[enc_width + 1] = if r == 1 { 1.0 } else { 0.0 };
                } else {
                    feat.fill(0.0);
                }
                let fa = &mut cache.features_action
                    [row * (FEATURES + ACTIONS)..(row + 1) * (FEATURES + ACTIONS)];
                fa[..FEATURES]
                    .copy_from_slice(&cache.features[row * FEATURES..(row + 1) * FEATURES]);
                for a in 0..ACTIONS {
                    fa[FEATURES + a] = if present {
                        batch.actions[row * ACTIONS + a]
                    } else {
                        0.0
                    };
                }
            }
        }
        self.obs_embedding
            .forward(&cache.features, rows, &mut cache.embedded_obs);
        self.obs_action_embedding.forward(
            &cache.features_action,
            rows,
            &mut cache.embedded_obs_action,
        );
        // Sets: first every team's value set (all obs-only), then one baseline set per (team, agent i):
        // agent i obs-only, its mates obs+action.
        let sets = team_steps * (1 + slots);
        fit(&mut cache.sets, sets * slots * HIDDEN);
        fit(&mut cache.set_mask, sets * slots);
        for g in 0..team_steps {
            for set in 0..=slots {
                let set_index = if set == 0 {
                    g
                } else {
                    team_steps + g * slots + (set - 1)
                };
                for j in 0..slots {
                    let row = g * slots + j;
                    let source = if set == 0 || set - 1 == j {
                        &cache.embedded_obs.out[row * HIDDEN..(row + 1) * HIDDEN]
                    } else {
                        &cache.embedded_obs_action.out[row * HIDDEN..(row + 1) * HIDDEN]
                    };
                    let dest = set_index * slots + j;
                    let absent = batch.absent[row];
                    cache.set_mask[dest] = absent;
                    let target = &mut cache.sets[dest * HIDDEN..(dest + 1) * HIDDEN];
                    if absent != 0.0 {
                        target.fill(0.0);
                    } else {
                        target.copy_from_slice(source);
                    }
                }
            }
        }
        self.attention.forward(
            &cache.sets,
            &cache.set_mask,
            sets,
            slots,
            &mut cache.attention,
        );
        self.trunk1
            .forward(&cache.attention.pooled, sets, &mut cache.trunk1);
        self.trunk2
            .forward(&cache.trunk1.out, sets, &mut cache.trunk2);
        fit(&mut cache.head_in, sets * (HIDDEN + 1));
        for s in 0..sets {
            let present: f32 = cache.set_mask[s * slots..(s + 1) * slots]
                .iter()
                .map(|m| 1.0 - m)
                .sum();
            let row = &mut cache.head_in[s * (HIDDEN + 1)..(s + 1) * (HIDDEN + 1)];
            row[..HIDDEN].copy_from_slice(&cache.trunk2.out[s * HIDDEN..(s + 1) * HIDDEN]);
            row[HIDDEN] = self.normalized_count(present);
        }
        self.heads.forward(&cache.head_in, sets, &mut cache.heads);
    }

    /// `(team_steps, STREAMS)` values of the last forward pass.
    pub fn values<'c>(&self, cache: &'c CriticCache) -> &'c [f32] {
        &cache.heads.out[..cache.team_steps * STREAMS]
    }
    /// `(team_steps · slots, STREAMS)` baselines of the last forward pass.
    pub fn baselines<'c>(&self, cache: &'c CriticCache) -> &'c [f32] {
        &cache.heads.out[cache.team_steps * STREAMS..]
    }

    /// Back-propagates d values `(team_steps, STREAMS)` and d baselines `(team_steps · slots, STREAMS)`.
    pub fn backward(
        &mut self,
        cache: &mut CriticCache,
        dvalues: &[f32],
        dbaselines: &[f32],
        workers: usize,
    ) {
        let (team_steps, slots) = (cache.team_steps, cache.slots);
        let sets = team_steps * (1 + slots);
        let mut dheads = Vec::with_capacity(sets * STREAMS);
        dheads.extend_from_slice(dvalues);
        dheads.extend_from_slice(dbaselines);
        let mut dhead_in = vec![0.0; sets * (HIDDEN + 1)];
        self.heads.backward(
            &cache.head_in,
            &cache.heads,
            &mut dheads,
            Some(&mut dhead_in),
            false,
        );
        let mut dtrunk2: Vec<f32> = dhead_in
            .chunks_exact(HIDDEN + 1)
            .flat_map(|row| row[..HIDDEN].iter().copied())
            .collect();
        let mut dtrunk1 = vec![0.0; sets * HIDDEN];
        self.trunk2.backward(
            &cache.trunk1.out,
            &cache.trunk2,
            &mut dtrunk2,
            Some(&mut dtrunk1),
            false,
        );
        let mut dpooled = vec![0.0; sets * HIDDEN];
        self.trunk1.backward(
            &cache.attention.pooled,
            &cache.trunk1,
            &mut dtrunk1,
            Some(&mut dpooled),
            false,
        );
        let mut dsets = Vec::new();
        self.attention
            .backward(&cache.attention, &dpooled, &mut dsets);
        let rows = team_steps * slots;
        let mut dobs = vec![0.0; rows * HIDDEN];
        let mut dobs_action = vec![0.0; rows * HIDDEN];
        for g in 0..team_steps {
            for set in 0..=slots {
                let set_index = if set == 0 {
                    g
                } else {
                    team_steps + g * slots + (set - 1)
                };
                for j in 0..slots {
                    let row = g * slots + j;
                    let src = set_index * slots + j;
                    if cache.set_mask[src] != 0.0 {
                        continue;
                    }
                    let target = if set == 0 || set - 1 == j {
                        &mut dobs
                    } else {
                        &mut dobs_action
                    };
                    for (t, d) in target[row * HIDDEN..(row + 1) * HIDDEN]
                        .iter_mut()
                        .zip(&dsets[src * HIDDEN..(src + 1) * HIDDEN])
                    {
                        *t += d;
                    }
                }
            }
        }
        let mut dfeatures = vec![0.0; rows * FEATURES];
        self.obs_embedding.backward(
            &cache.features,
            &cache.embedded_obs,
            &mut dobs,
            Some(&mut dfeatures),
            false,
        );
        let mut dfeatures_action = vec![0.0; rows * (FEATURES + ACTIONS)];
        self.obs_action_embedding.backward(
            &cache.features_action,
            &cache.embedded_obs_action,
            &mut dobs_action,
            Some(&mut dfeatures_action),
            false,
        );
        let enc_width = ObsEncoder::width();
        let counts = [workers, slots - workers];
        let mut denc = [
            vec![0.0; team_steps * counts[0] * enc_width],
            vec![0.0; team_steps * counts[1] * enc_width],
        ];
        for g in 0..team_steps {
            for s in 0..slots {
                let row = g * slots + s;
                if cache.set_mask[g * slots + s] != 0.0 {
                    continue;
                }
                let (r, within) = if s < workers {
                    (0, s)
                } else {
                    (1, s - workers)
                };
                let dest = &mut denc[r][(g * counts[r] + within) * enc_width..][..enc_width];
                let a = &dfeatures[row * FEATURES..][..enc_width];
                let b = &dfeatures_action[row * (FEATURES + ACTIONS)..][..enc_width];
                for ((d, x), y) in dest.iter_mut().zip(a).zip(b) {
                    *d = x + y;
                }
            }
        }
        for role in Role::ALL {
            let r = role.index();
            if counts[r] > 0 {
                self.encoders[r].backward(&mut cache.encoders[r], &denc[r]);
            }
        }
    }
}

impl Module for Critic {
    fn visit(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.encoders[0].visit(&format!("{prefix}.encoder.worker"), f);
        self.encoders[1].visit(&format!("{prefix}.encoder.station"), f);
        self.obs_embedding
            .visit(&format!("{prefix}.obs_embedding"), f);
        self.obs_action_embedding
            .visit(&format!("{prefix}.obs_action_embedding"), f);
        self.attention.visit(&format!("{prefix}.attention"), f);
        self.trunk1.visit(&format!("{prefix}.trunk1"), f);
        self.trunk2.visit(&format!("{prefix}.trunk2"), f);
        self.heads.visit(&format!("{prefix}.heads"), f);
    }
}

// ---------------------------------------------------------------------------------------------------------

/// Multiplier and forward-loss weight of the ICM loss, hard-coded in ML-Agents (`docs/algorithms.md` §3).
pub const CURIOSITY_LOSS_MULTIPLIER: f32 = 10.0;
pub const CURIOSITY_FORWARD_WEIGHT: f32 = 0.2;

/// The curiosity module of one role (`docs/algorithms.md` §3): state encoder φ, inverse and forward models.
#[derive(Clone, Debug)]
pub struct Curiosity {
    pub encoder: ObsEncoder,
    pub phi1: Dense,
    pub phi2: Dense,
    pub inverse1: Dense,
    pub inverse2: Dense,
    pub forward1: Dense,
    pub forward2: Dense,
}

#[derive(Clone, Debug, Default)]
pub struct CuriosityCache {
    batch: usize,
    stacked: Vec<f32>,
    encoder: ObsCache,
    phi1: DenseCache,
    phi2: DenseCache,
    inverse_in: Vec<f32>,
    inverse1: DenseCache,
    inverse2: DenseCache,
    forward_in: Vec<f32>,
    forward1: DenseCache,
    forward2: DenseCache,
}

/// ICM losses of one batch.
#[derive(Clone, Copy, Debug, Default)]
pub struct CuriosityLoss {
    pub total: f32,
    pub forward: f32,
    pub inverse: f32,
}

impl Curiosity {
    /// A curiosity module for the paper's observation.
    pub fn new(role: Role, rng: &mut ChaCha8Rng) -> Curiosity {
        Curiosity::observing(role, ObservationOptions::default(), rng)
    }
    /// A curiosity module for the observation with `options`.
    pub fn observing(role: Role, options: ObservationOptions, rng: &mut ChaCha8Rng) -> Curiosity {
        let k = Init::KaimingNormal(1.0);
        Curiosity {
            encoder: ObsEncoder::new(ObservationLayout::with(role, options), rng),
            phi1: Dense::new(ObsEncoder::width(), HIDDEN, Activation::Swish, k, rng),
            phi2: Dense::new(HIDDEN, HIDDEN, Activation::Swish, k, rng),
            inverse1: Dense::new(2 * HIDDEN, CURIOSITY_HIDDEN, Activation::Swish, k, rng),
            inverse2: Dense::new(CURIOSITY_HIDDEN, ACTIONS, Activation::Identity, k, rng),
            forward1: Dense::new(
                HIDDEN + ACTIONS,
                CURIOSITY_HIDDEN,
                Activation::Swish,
                k,
                rng,
            ),
            forward2: Dense::new(CURIOSITY_HIDDEN, HIDDEN, Activation::Identity, k, rng),
        }
    }

    /// Runs φ on `obs` and `next_obs` (each `(batch, len)`), the inverse and the forward model.
    pub fn forward(
        &self,
        obs: &[f32],
        next_obs: &[f32],
        actions: &[f32],
        batch: usize,
        cache: &mut CuriosityCache,
    ) {
        cache.batch = batch;
        cache.stacked.clear();
        cache.stacked.extend_from_slice(obs);
        cache.stacked.extend_from_slice(next_obs);
        self.encoder
            .forward(&cache.stacked, 2 * batch, None, &mut cache.encoder);
        self.phi1
            .forward(&cache.encoder.out, 2 * batch, &mut cache.phi1);
        self.phi2
            .forward(&cache.phi1.out, 2 * batch, &mut cache.phi2);
        let phi = &cache.phi2.out;
        fit(&mut cache.inverse_in, batch * 2 * HIDDEN);
        fit(&mut cache.forward_in, batch * (HIDDEN + ACTIONS));
        for b in 0..batch {
            let now = &phi[b * HIDDEN..(b + 1) * HIDDEN];
            let next = &phi[(batch + b) * HIDDEN..(batch + b + 1) * HIDDEN];
            let inv = &mut cache.inverse_in[b * 2 * HIDDEN..(b + 1) * 2 * HIDDEN];
            inv[..HIDDEN].copy_from_slice(now);
            inv[HIDDEN..].copy_from_slice(next);
            let fwd = &mut cache.forward_in[b * (HIDDEN + ACTIONS)..(b + 1) * (HIDDEN + ACTIONS)];
            fwd[..HIDDEN].copy_from_slice(now);
            fwd[HIDDEN..].copy_from_slice(&actions[b * ACTIONS..(b + 1) * ACTIONS]);
        }
        self.inverse1
            .forward(&cache.inverse_in, batch, &mut cache.inverse1);
        self.inverse2
            .forward(&cache.inverse1.out, batch, &mut cache.inverse2);
        self.forward1
            .forward(&cache.forward_in, batch, &mut cache.forward1);
        self.forward2
            .forward(&cache.forward1.out, batch, &mut cache.forward2);
    }

    /// Per-sample prediction error `0.5 · Σ (φ(s') − φ̂)²` of the last forward pass (before capping).
    pub fn prediction_errors(&self, cache: &CuriosityCache, out: &mut Vec<f32>) {
        let batch = cache.batch;
        out.clear();
        for b in 0..batch {
            let next = &cache.phi2.out[(batch + b) * HIDDEN..(batch + b + 1) * HIDDEN];
            let pred = &cache.forward2.out[b * HIDDEN..(b + 1) * HIDDEN];
            out.push(
                0.5 * next
                    .iter()
                    .zip(pred)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f32>(),
            );
        }
    }

    /// Loss `10 · (0.2 · L_F + 0.8 · L_I)` of the last forward pass and its gradients (no stop-gradient:
    /// φ(s') is trained through both the prediction and the target, as in ML-Agents).
    pub fn backward(&mut self, cache: &mut CuriosityCache, actions: &[f32]) -> CuriosityLoss {
        let batch = cache.batch;
        let n = batch as f32;
        let scale = CURIOSITY_LOSS_MULTIPLIER;
        let mut inverse_loss = 0.0;
        let mut dinv2 = vec![0.0; batch * ACTIONS];
        for b in 0..batch {
            for a in 0..ACTIONS {
                let diff = cache.inverse2.out[b * ACTIONS + a] - actions[b * ACTIONS + a];
                inverse_loss += diff * diff / n;
                dinv2[b * ACTIONS + a] = scale * (1.0 - CURIOSITY_FORWARD_WEIGHT) * 2.0 * diff / n;
            }
        }
        let mut forward_loss = 0.0;
        let mut dfwd2 = vec![0.0; batch * HIDDEN];
        let mut dphi = vec![0.0; 2 * batch * HIDDEN];
        for b in 0..batch {
            for h in 0..HIDDEN {
                let next = cache.phi2.out[(batch + b) * HIDDEN + h];
                let diff = cache.forward2.out[b * HIDDEN + h] - next;
                forward_loss += 0.5 * diff * diff / n;
                let g = scale * CURIOSITY_FORWARD_WEIGHT * diff / n;
                dfwd2[b * HIDDEN + h] = g;
                dphi[(batch + b) * HIDDEN + h] -= g;
            }
        }
        let mut dinv1 = vec![0.0; batch * CURIOSITY_HIDDEN];
        self.inverse2.backward(
            &cache.inverse1.out,
            &cache.inverse2,
            &mut dinv2,
            Some(&mut dinv1),
            false,
        );
        let mut dinv_in = vec![0.0; batch * 2 * HIDDEN];
        self.inverse1.backward(
            &cache.inverse_in,
            &cache.inverse1,
            &mut dinv1,
            Some(&mut dinv_in),
            false,
        );
        let mut dfwd1 = vec![0.0; batch * CURIOSITY_HIDDEN];
        self.forward2.backward(
            &cache.forward1.out,
            &cache.forward2,
            &mut dfwd2,
            Some(&mut dfwd1),
            false,
        );
        let mut dfwd_in = vec![0.0; batch * (HIDDEN + ACTIONS)];
        self.forward1.backward(
            &cache.forward_in,
            &cache.forward1,
            &mut dfwd1,
            Some(&mut dfwd_in),
            false,
        );
        for b in 0..batch {
            for h in 0..HIDDEN {
                dphi[b * HIDDEN + h] +=
                    dinv_in[b * 2 * HIDDEN + h] + dfwd_in[b * (HIDDEN + ACTIONS) + h];
                dphi[(batch + b) * HIDDEN + h] += dinv_in[b * 2 * HIDDEN + HIDDEN + h];
            }
        }
        let mut dphi1 = vec![0.0; 2 * batch * HIDDEN];
        self.phi2.backward(
            &cache.phi1.out,
            &cache.phi2,
            &mut dphi,
            Some(&mut dphi1),
            false,
        );
        let mut denc = vec![0.0; 2 * batch * ObsEncoder::width()];
        self.phi1.backward(
            &cache.encoder.out,
            &cache.phi1,
            &mut dphi1,
            Some(&mut denc),
            false,
        );
        self.encoder.backward(&mut cache.encoder, &denc);
        CuriosityLoss {
            total: scale
                * (CURIOSITY_FORWARD_WEIGHT * forward_loss
                    + (1.0 - CURIOSITY_FORWARD_WEIGHT) * inverse_loss),
            forward: forward_loss,
            inverse: inverse_loss,
        }
    }
}

impl Module for Curiosity {
    fn visit(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.encoder.visit(&format!("{prefix}.encoder"), f);
        self.phi1.visit(&format!("{prefix}.phi1"), f);
        self.phi2.visit(&format!("{prefix}.phi2"), f);
        self.inverse1.visit(&format!("{prefix}.inverse1"), f);
        self.inverse2.visit(&format!("{prefix}.inverse2"), f);
        self.forward1.visit(&format!("{prefix}.forward1"), f);
        self.forward2.visit(&format!("{prefix}.forward2"), f);
    }
}
