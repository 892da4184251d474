//! Lower bounds on T_finish, from the scenario and its map alone (`docs/algorithms.md` §6):
//! what any planner's result is measured against.

use crate::{Map, Scenario};

/// Lower bounds on T_finish in seconds: sweeping alone, and sweeping plus the docked time the energy
/// budget forces.
#[derive(Debug, Clone, Copy)]
pub struct LowerBound {
    pub sweep: f64,
    pub with_recharge: f64,
}

/// Coverable area / (workers x cover width x max speed); then the energy that sweep needs beyond the full
/// batteries must be charged while docked (not covering) at `charge_rate`, which adds to the time.
pub fn lower_bound(scenario: &Scenario, map: &Map) -> LowerBound {
    let w = &scenario.workers;
    let area = map.coverable_count as f64 * map.point_area as f64;
    let workers = w.count as f64;
    let worker_seconds = area / (2.0 * w.cover_radius as f64 * w.max_linear_speed as f64);
    let sweep = worker_seconds / workers;
    let deficit =
        (worker_seconds * w.discharge_rate as f64 - workers * w.energy_capacity as f64).max(0.0);
    let with_recharge = (worker_seconds + deficit / w.charge_rate as f64) / workers;
    LowerBound {
        sweep,
        with_recharge,
    }
}
