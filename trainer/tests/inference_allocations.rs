//! Steady-state inference of the learned planner does not allocate: after the first step has sized every
//! buffer, a step of `LearnedPlanner::act` (observations, both actors, actions) makes no heap allocation.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use tender_agents::Planner;
use tender_trainer::LearnedPlanner;
use tender_trainer::planner::Acting;
use tender_trainer::poca::{Hyperparameters, Networks};
use tender_world::{EnergyMode, Scenario, World};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every method forwards to the system allocator unchanged; counting has no effect on the memory.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same layout contract as our caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn learned_planner_steps_without_allocating() {
    steps_without_allocating(Hyperparameters::default());
}

#[test]
fn learned_planner_with_marked_uncovered_area_steps_without_allocating() {
    steps_without_allocating(Hyperparameters {
        mark_uncovered: true,
        ..Hyperparameters::default()
    });
}

fn steps_without_allocating(hyper: Hyperparameters) {
    let mut world = World::new(Scenario::load("star").unwrap(), EnergyMode::Hard);
    world.reset(0);
    let [worker, station] = Networks::new(0).actors;
    let mut planner = LearnedPlanner::new([worker, station], Acting::of(&hyper), "star".into());
    planner.reset(&world);
    let mut actions = vec![[0.0f32; 2]; world.agent_count()];
    for _ in 0..3 {
        planner.act(&world, &mut actions);
        world.step(&actions);
    }
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for _ in 0..20 {
        planner.act(&world, &mut actions);
    }
    let made = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert_eq!(
        made, 0,
        "{made} allocations in 20 steady-state inference steps"
    );
    assert!(
        actions
            .iter()
            .all(|a| a[0].is_finite() && a[1].is_finite() && a[0].abs() <= 1.0)
    );
}
