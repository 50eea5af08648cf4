//! Cost of one plant step, one observer step, one controller step and one whole
//! in-process cycle, and the in-process simulation's throughput (10 s at 10 kHz).
//!
//! Run: `cargo bench -p scenario --bench loop_steps`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use quadloop_core::{ActuatorCommand, RigidBodyState};
use scenario::config::preset;
use scenario::sim::{simulate, InProcessLoop};
use scenario::validate::validate;

fn steps(c: &mut Criterion) {
    let config = preset("paper").expect("preset");
    let p = config.vehicle;
    let mut plant = plant::Plant::new(&config.plant, &p, RigidBodyState::default()).expect("valid");
    let command = ActuatorCommand::hover(1.3 * p.hover_thrust_n());
    c.bench_function("plant step (RK4, one step per period)", |b| {
        b.iter(|| plant.step(black_box(&command), 1e-3))
    });

    let mut observer = estimator::HighGainObserver::new(&config.observer, 1e-3).expect("valid");
    observer.step([0.0; 3], 0.0, [0.0; 3]).expect("init");
    // A steady rate (lockstep, the in-process loop) repeats the interval, and the
    // observer reuses its update; a realtime plant's intervals differ every sample.
    c.bench_function(
        "observer step (discrete HGO, same interval: update reused)",
        |b| b.iter(|| observer.step(black_box([0.1, 0.2, 0.3]), black_box(1e-3), [0.0; 3])),
    );
    let mut odd = false;
    c.bench_function(
        "observer step (discrete HGO, new interval: update recomputed)",
        |b| {
            b.iter(|| {
                odd = !odd;
                let interval = if odd { 1.0001e-3 } else { 0.9999e-3 };
                observer.step(black_box([0.1, 0.2, 0.3]), black_box(interval), [0.0; 3])
            })
        },
    );

    let mut controller =
        controller::FlatnessController::new(&config.controller, &p, 1.3 * p.hover_thrust_n())
            .expect("valid");
    let trajectory = quadloop_core::TrajectorySpec::paper()
        .build("trajectory")
        .expect("valid");
    let reference = trajectory.sample(3.0);
    let estimate = reference.chain();
    c.bench_function("controller step", |b| {
        b.iter(|| controller.step(black_box(&reference), black_box(&estimate), 1e-3))
    });
    c.bench_function("reference sample", |b| {
        b.iter(|| trajectory.sample(black_box(3.0)))
    });

    let scenario = validate(config.clone(), false).expect("valid");
    c.bench_function("whole cycle (in process)", |b| {
        // Cycles run in order from a fresh loop, restarted (untimed) at the end of the
        // trajectory, so every timed cycle is a normal one.
        b.iter_custom(|iters| {
            let mut total = std::time::Duration::ZERO;
            let mut done = 0;
            while done < iters {
                let mut sim = InProcessLoop::new(&scenario).expect("builds");
                let chunk = (iters - done).min(scenario.cycles);
                let start = std::time::Instant::now();
                for k in 0..chunk {
                    black_box(sim.cycle(k).ok());
                }
                total += start.elapsed();
                done += chunk;
            }
            total
        })
    });

    let mut config_10k = config;
    config_10k.run.rate_hz = 10_000.0;
    let scenario_10k = validate(config_10k, false).expect("valid");
    let mut group = c.benchmark_group("simulation");
    group.sample_size(10);
    group.throughput(Throughput::Elements(scenario_10k.cycles));
    group.bench_function("10 s at 10 kHz, in process", |b| {
        b.iter(|| simulate(black_box(&scenario_10k)).expect("runs"))
    });
    group.finish();
}

criterion_group!(benches, steps);
criterion_main!(benches);
