//! Per-step work allocates nothing: a counting global allocator watches every step.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use scenario::config::preset;
use scenario::sim::InProcessLoop;
use scenario::validate::validate;

struct CountingAllocator;

thread_local! {
    // Const-initialized: reading it never allocates.
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn allocations_during(f: impl FnOnce()) -> u64 {
    let before = ALLOCATIONS.with(|a| a.get());
    f();
    ALLOCATIONS.with(|a| a.get()) - before
}

#[test]
fn the_counter_sees_allocations() {
    let n = allocations_during(|| {
        let v: Vec<u64> = Vec::with_capacity(16);
        std::hint::black_box(v);
    });
    assert_eq!(n, 1);
}

#[test]
fn whole_cycles_allocate_nothing() {
    for name in ["paper", "noisy", "noisy-adaptive"] {
        let scenario = validate(preset(name).expect("preset"), false).expect("valid");
        let mut sim = InProcessLoop::new(&scenario).expect("builds");
        // Each cycle runs the plant step, the observer step and the controller step.
        let n = allocations_during(|| {
            for k in 0..2000 {
                std::hint::black_box(sim.cycle(k).expect("completes"));
            }
        });
        assert_eq!(n, 0, "{name}: 2000 cycles allocated {n} times");
    }
}

#[test]
fn each_step_allocates_nothing() {
    let config = preset("paper").expect("preset");
    let p = config.vehicle;
    let mut plant = plant::Plant::new(&config.plant, &p, quadloop_core::RigidBodyState::default())
        .expect("valid");
    let mut observer = estimator::HighGainObserver::new(&config.observer, 1e-3).expect("valid");
    let mut controller =
        controller::FlatnessController::new(&config.controller, &p, p.hover_thrust_n())
            .expect("valid");
    let reference = quadloop_core::FlatReference::default();
    let command = quadloop_core::ActuatorCommand::hover(p.hover_thrust_n());
    assert_eq!(
        allocations_during(|| plant.step(&command, 1e-3)),
        0,
        "plant step"
    );
    assert_eq!(
        allocations_during(|| {
            plant.measure();
        }),
        0,
        "plant measure"
    );
    for _ in 0..3 {
        let n = allocations_during(|| {
            observer.step([0.0; 3], 1e-3, [0.0; 3]).expect("finite");
        });
        assert_eq!(n, 0, "observer step");
    }
    let estimate = *observer.estimate();
    let n = allocations_during(|| {
        controller
            .step(&reference, &estimate, 1e-3)
            .expect("feasible");
    });
    assert_eq!(n, 0, "controller step");
}
