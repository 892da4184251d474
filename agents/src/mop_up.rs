//! A team planner with the baselines' mop-up: an inner planner drives the team, and a worker that stops
//! finding new ground (less than [`MopUpRule::area`] covered in [`MopUpRule::idle_seconds`] of being free
//! to work; by default [`MOP_UP_AREA`] in [`MOP_UP_IDLE_SECONDS`]) follows greedy's nearest-uncovered rule
//! from then on, as every baseline's workers do once their routes
//! are done (`README.md`, "Planners"). Made for the learned team, whose workers cover most of a campus
//! sooner than the baselines and then leave slivers along walls that they never come back for
//! (`docs/learning.md`); its stations stay the inner planner's.

use glam::Vec2;
use tender_world::{Action, Role, World};

use crate::{GreedyPlanner, Planner};

/// What a planner spec ends with to get the mop-up (`learned+mop-up`, or `learned+mop-up:SECONDS:AREA`
/// for another rule: [`MopUpRule::parse`]).
pub const MOP_UP_SUFFIX: &str = "+mop-up";
/// Simulated seconds of being free to work (not docked, not exhausted) ...
///
/// With [`MOP_UP_AREA`], tuned on world seeds 2000-2019 (apart from the test seeds 0-9) of corridor and the
/// two campus maps with their shipped policies, out of a grid of 10-120 s and 1-100 m² (`docs/learning.md`,
/// "The mop-up's rule, tuned"); the first rule, 1 m² in 60 s, was 5-12% slower on the campus.
pub const MOP_UP_IDLE_SECONDS: f32 = 40.0;
/// ... in which a worker covering less than this many square metres of new ground switches to the mop-up.
/// A campus worker at its top speed sweeps about eight times as much in that time on open ground
/// (a 4 m cover width at 1 m/s).
pub const MOP_UP_AREA: f32 = 20.0;

/// When a worker switches: less than `area` square metres of new ground in `idle_seconds` of being free.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MopUpRule {
    pub idle_seconds: f32,
    pub area: f32,
}

impl Default for MopUpRule {
    fn default() -> MopUpRule {
        MopUpRule {
            idle_seconds: MOP_UP_IDLE_SECONDS,
            area: MOP_UP_AREA,
        }
    }
}

impl MopUpRule {
    /// The rule of what follows [`MOP_UP_SUFFIX`] in a spec: nothing (the default rule) or
    /// `:SECONDS:AREA` (e.g. `:30:5`: less than 5 m² in 30 s), both positive and finite.
    pub fn parse(rest: &str) -> Result<MopUpRule, String> {
        if rest.is_empty() {
            return Ok(MopUpRule::default());
        }
        let bad = || {
            format!(
                "`{MOP_UP_SUFFIX}{rest}`: expected `{MOP_UP_SUFFIX}` or `{MOP_UP_SUFFIX}:SECONDS:AREA` \
                 (e.g. `{MOP_UP_SUFFIX}:30:5`: a worker covering less than 5 m² in 30 s of being free \
                 switches), both positive numbers"
            )
        };
        let fields: Vec<&str> = rest.strip_prefix(':').ok_or_else(bad)?.split(':').collect();
        let [seconds, area] = fields[..] else {
            return Err(bad());
        };
        let number = |text: &str| {
            text.parse::<f32>()
                .ok()
                .filter(|x| x.is_finite() && *x > 0.0)
        };
        match (number(seconds), number(area)) {
            (Some(idle_seconds), Some(area)) => Ok(MopUpRule { idle_seconds, area }),
            _ => Err(bad()),
        }
    }
}

/// The mop-up's takeover on its own, without an inner planner: it watches every worker's new ground and,
/// once a worker switches, drives it with greedy's nearest-uncovered rule for the rest of the episode. The
/// [`MopUp`] planner puts it after its inner planner; the trainer puts it after the policy in its training
/// worlds, so that training episodes end the way evaluated ones do (`tender_trainer`'s `mop_up_seconds`).
/// Call [`MopUpTakeover::act`] once per world step, after whatever else chose the actions.
pub struct MopUpTakeover {
    rule: MopUpRule,
    greedy: GreedyPlanner,
    mop_up: Vec<Action>,
    /// Per worker: points covered since its last progress mark ...
    progress: Vec<u32>,
    /// ... free steps since then ...
    idle_steps: Vec<u32>,
    /// ... and whether it has switched to the mop-up (for the rest of the episode).
    switched: Vec<bool>,
}

impl MopUpTakeover {
    pub fn new(rule: MopUpRule) -> MopUpTakeover {
        let mut greedy = GreedyPlanner::default();
        greedy.plan_only(Role::Worker);
        MopUpTakeover {
            rule,
            greedy,
            mop_up: Vec::new(),
            progress: Vec::new(),
            idle_steps: Vec::new(),
            switched: Vec::new(),
        }
    }

    pub fn rule(&self) -> MopUpRule {
        self.rule
    }

    /// Called after every reset of the world: no worker has switched.
    pub fn reset(&mut self, world: &World) {
        self.greedy.reset(world);
        let m = world.worker_count();
        self.progress = vec![0; m];
        self.idle_steps = vec![0; m];
        self.switched = vec![false; m];
    }

    /// Which workers have switched to the mop-up so far.
    pub fn switched(&self) -> &[bool] {
        &self.switched
    }

    /// Counts the last step's new ground of every worker not yet switched, then writes greedy's action over
    /// `actions` (`[agent]`) for every switched worker; the other agents' actions are left as they are.
    pub fn act(&mut self, world: &World, actions: &mut [Action]) {
        self.count_progress(world);
        if self.switched.iter().any(|&s| s) {
            self.mop_up.clear();
            self.mop_up.resize(actions.len(), [0.0, 0.0]);
            self.greedy.spread_claims(&self.switched);
            self.greedy.act(world, &mut self.mop_up);
            for (w, _) in self.switched.iter().enumerate().filter(|(_, s)| **s) {
                actions[w] = self.mop_up[w];
            }
        }
    }

    /// Greedy's verdict on what is beyond the team, once every worker mops up.
    fn give_up(&self, world: &World) -> Option<String> {
        self.greedy.give_up(world)
    }

    /// Counts the last step's new ground of every worker still driven by the inner planner.
    fn count_progress(&mut self, world: &World) {
        let s = world.scenario();
        let res = s.sim.raster_resolution;
        let enough = (self.rule.area / (res * res)).ceil() as u32;
        let patience = (self.rule.idle_seconds / s.sim.dt).round() as u32;
        for (w, &credit) in world.coverage_credit().iter().enumerate() {
            if self.switched[w] || world.docked_on(w).is_some() || world.is_exhausted(w) {
                continue;
            }
            self.progress[w] += credit;
            if self.progress[w] >= enough {
                self.progress[w] = 0;
                self.idle_steps[w] = 0;
            } else {
                self.idle_steps[w] += 1;
                self.switched[w] = self.idle_steps[w] >= patience;
            }
        }
    }
}

/// See the module documentation.
pub struct MopUp {
    inner: Box<dyn Planner>,
    takeover: MopUpTakeover,
    /// Whether this planner plans the workers at all ([`Planner::plan_only`]).
    workers_planned: bool,
}

impl MopUp {
    /// The default rule ([`MOP_UP_AREA`] in [`MOP_UP_IDLE_SECONDS`]).
    pub fn new(inner: Box<dyn Planner>) -> MopUp {
        MopUp::with_rule(inner, MopUpRule::default())
    }

    pub fn with_rule(inner: Box<dyn Planner>, rule: MopUpRule) -> MopUp {
        MopUp {
            inner,
            takeover: MopUpTakeover::new(rule),
            workers_planned: true,
        }
    }

    /// Which workers have switched to the mop-up so far.
    pub fn switched(&self) -> &[bool] {
        self.takeover.switched()
    }
}

impl Planner for MopUp {
    fn name(&self) -> &'static str {
        "mop-up"
    }

    fn reset(&mut self, world: &World) {
        self.inner.reset(world);
        self.takeover.reset(world);
    }

    fn act(&mut self, world: &World, actions: &mut [Action]) {
        self.inner.act(world, actions);
        if self.workers_planned {
            self.takeover.act(world, actions);
        }
    }

    fn plan_only(&mut self, role: Role) {
        self.inner.plan_only(role);
        self.workers_planned = role == Role::Worker;
    }

    fn waits(&self) -> u32 {
        self.inner.waits()
    }

    fn give_up(&self, world: &World) -> Option<String> {
        // Once every worker mops up, greedy's reach decides what is beyond the team.
        let switched = self.takeover.switched();
        if !switched.is_empty() && switched.iter().all(|&s| s) {
            self.takeover.give_up(world)
        } else {
            self.inner.give_up(world)
        }
    }

    fn planned_paths(&self) -> Vec<(usize, Vec<Vec2>)> {
        self.inner.planned_paths()
    }
}
