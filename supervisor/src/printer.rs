//! The console's report of a run: what `sim` and `run` print after the run, from its
//! summary and the loop's report (the files hold the same numbers).

use std::path::Path;

use run_files::summary::Summary;

pub(crate) fn print_live(r: &viewer::live::LiveReport) {
    let clients = match r.clients {
        1 => "1 client".to_owned(),
        n => format!("{n} clients"),
    };
    stdout_line!(
        "  live view on {}: {clients}, {} messages sent (each channel at {} Hz); dropped for the live view only (the record is whole): {} records the server was behind on, {} messages a client read too slowly{}",
        r.address,
        r.messages_sent,
        r.rate_hz,
        r.records_dropped,
        r.messages_dropped,
        if r.connections_refused > 0 {
            format!("; {} connections refused (not the Foxglove protocol)", r.connections_refused)
        } else {
            String::new()
        }
    );
    if let Some(e) = &r.error {
        stdout_line!("  live view: {e}");
    }
}

/// `cycles`: the run's recorded cycles; `first_judged`: the first cycle after the
/// warm-up, from which latencies and deadlines are counted.
pub(crate) fn print_loop(r: &launcher::LoopReport, cycles: u64, first_judged: u64) {
    let t = &r.timing;
    let e = &t.end_to_end;
    stdout_line!(
        "  loop latency (measurement published -> command at the plant): p50 {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us",
        e.p50_us, e.p99_us, e.p999_us, e.max_us
    );
    // Why the count differs from the run's cycles, said once: the deadline lines
    // count the same cycles.
    let unjudged = cycles.saturating_sub(e.count);
    let others = unjudged.saturating_sub(first_judged + 1);
    stdout_line!(
        "    over {} of the {cycles} cycles: not the {first_judged} of the warm-up, nor the last (no later sample reports its command){}",
        e.count,
        if others > 0 {
            format!(", nor {others} with a frame dropped or never recorded")
        } else {
            String::new()
        }
    );
    let c = &t.compute;
    stdout_line!(
        "  compute p50 / p99: plant {:.2} / {:.2} us, estimator {:.2} / {:.2} us, controller {:.2} / {:.2} us",
        c.plant.p50_us, c.plant.p99_us, c.estimator.p50_us, c.estimator.p99_us, c.controller.p50_us, c.controller.p99_us
    );
    if let Some(j) = &t.tick_jitter {
        stdout_line!(
            "  plant tick jitter: p50 {:.1} us  p99 {:.1} us  max {:.1} us",
            j.p50_us,
            j.p99_us,
            j.max_us
        );
    }
    for (role, s) in r.processes.scheduling() {
        stdout_line!("  {role}: {} on cores {:?}", s.policy, s.cores_allowed);
        for f in &s.fallbacks {
            stdout_line!("  {role}: fell back: {f}");
        }
    }
    if let Some(g) = &r.growth_rate {
        print_growth_rate(g);
    }
    if let Some(plant) = &r.processes.plant {
        if let Some(link) = &plant.stage.vehicle_link {
            stdout_line!(
                "  plant: {}: {} messages sent, {} answers awaited and received, {} skipped, {} refused",
                link.link,
                link.messages_sent,
                link.answers_received,
                link.answers_skipped,
                link.messages_refused
            );
        }
        if let Some(error) = &plant.stage.error {
            stdout_line!("  plant: its loop failed: {error}");
        }
    }
    if r.measurements_saturated > 0 {
        stdout_line!(
            "  rotor saturation: {} measurements said a rotor was at its thrust limit",
            r.measurements_saturated
        );
    }
    if let Some(d) = &r.deadlines {
        print_deadlines(d);
    }
    let lost: u64 = r.observed.values().map(|i| i.missing + i.rejected).sum();
    stdout_line!(
        "  run {}: connected in {:.3} s, frames the supervisor missed or rejected: {lost}, iceoryx2 files left: {}",
        r.run_id, r.connect_time_s, r.resources_left
    );
}

/// The deadline counts, each said once with what it counts (docs/outputs.md has the
/// same words for summary.json's `loop.deadlines`).
pub(crate) fn print_deadlines(d: &launcher::watch::DeadlineReport) {
    let c = &d.counts;
    let [to_estimator, to_controller, to_plant] = c.stage_late;
    stdout_line!(
        "  deadlines ({:.0} us from sample to command at the plant): {} of {} judged cycles missed",
        d.deadline_us,
        c.misses(),
        c.cycles_checked
    );
    stdout_line!(
        "    the loop's {}: a stage over its budget {} (plant->estimator {to_estimator}, estimator->controller {to_controller}, controller->plant {to_plant}), a frame lost on the way {}",
        c.stage_late.iter().sum::<u64>() + c.lost,
        c.stage_late.iter().sum::<u64>(),
        c.lost
    );
    stdout_line!(
        "    the host's {}: in a host stall {} ({} stretches of stalled cycles), after a late tick of the plant's timer {}",
        c.host_stall + c.tick_late,
        c.host_stall,
        c.stall_episodes,
        c.tick_late
    );
    stdout_line!(
        "    host stalls seen, missed cycle or not: {} wake-ups over {} ms late; longest without a fresh command: {:.1} ms (failsafe at {} ms)",
        c.stalls_detected,
        d.config.stall_threshold_ms,
        c.longest_stale_us as f64 / 1e3,
        d.config.failsafe_stale_ms
    );
    if d.steal_monitored {
        stdout_line!(
            "    the hypervisor took {:.0} ms from the loop's cores (vCPU steal, seen growing in {} of the supervisor's ticks)",
            c.stolen_ns as f64 / 1e6,
            c.steal_events
        );
    }
}

pub(crate) fn print_summary(s: &Summary, dir: &Path) {
    stdout_line!(
        "{} {} at {} Hz: {} of {} cycles in {:.3} s ({:.0} cycles/s)",
        s.preset,
        s.status,
        s.rate_hz,
        s.cycles,
        s.cycles_planned,
        s.performance.wall_time_s,
        s.performance.cycles_per_second
    );
    stdout_line!("  verdict: {}", s.verdict.says);
    let mm = |v: [f64; 3]| {
        format!(
            "[{:.3}, {:.3}, {:.3}] mm",
            v[0] * 1e3,
            v[1] * 1e3,
            v[2] * 1e3
        )
    };
    stdout_line!(
        "  tracking rms {}  max {}",
        mm(s.tracking.rms_m),
        mm(s.tracking.max_m)
    );
    let e = &s.estimation.max_abs_after_s;
    let chain = |v: [f64; 4]| format!("[{:.2e}, {:.2e}, {:.2e}, {:.2e}]", v[0], v[1], v[2], v[3]);
    if s.estimation.cycles_after_settle == 0 {
        stdout_line!(
            "  estimation error not measured: the run ended before evaluation.settle_s = {} s",
            s.estimation.settle_s
        );
    } else {
        stdout_line!(
            "  estimation max |error| after {} s (pos m, vel m/s, acc m/s^2, jerk m/s^3):",
            s.estimation.settle_s
        );
        stdout_line!("    x {}  y {}  z {}", chain(e.x), chain(e.y), chain(e.z));
    }
    if let Some(k) = &s.kick {
        print_kick(k);
    }
    if let Some(a) = &s.observer.adaptive_eps_result {
        stdout_line!(
            "  adaptive eps: {:.4} at the end (from {:.4} to {:.4}, {} changes), measured noise {}",
            a.eps_final,
            a.eps_smallest,
            a.eps_largest,
            a.changes,
            a.noise_std_m
                .map_or("not yet measured".to_owned(), |n| format!("{n:.2e} m"))
        );
    }
    if let Some(r) = &s.replayed_timing {
        stdout_line!(
            "  on the timing of {} ({} samples over {:.3} s{})",
            r.source.as_deref().unwrap_or("a recorded run"),
            r.recorded_samples,
            r.recorded_span_s,
            if r.repeated { ", repeated" } else { "" }
        );
        match &r.not_bit_for_bit {
            None => stdout_line!(
                "  bit for bit: the run's own sample times, each command when its plant applied it"
            ),
            Some(why) => stdout_line!(
                "  not bit for bit: {why}; trajectory.csv's columns other than the sample times can differ from the run's"
            ),
        }
        if let Some(g) = &r.growth_rate {
            print_growth_rate(g);
        }
    }
    stdout_line!("  wrote {}", dir.display());
}

fn print_kick(k: &scenario::record::kick::KickResponse) {
    let rate = |r: Option<f64>| r.map_or("-".to_owned(), |r| format!("{r:.1} /s"));
    match (&k.fit, &k.not_fitted) {
        (Some(fit), _) => stdout_line!(
            "  kick of {} m at cycle {}: the estimation error decayed at {} over {} cycles ({:.2e} to {:.2e}{}); predicted over the same intervals {}, the run's observer rate {}, at the nominal period {}; measured / predicted {}",
            k.metres,
            k.cycle,
            rate(Some(fit.rate_per_s)),
            fit.cycles,
            fit.from,
            fit.to,
            if fit.reached_floor { ", two decades above its floor" } else { ", the record's end" },
            rate(k.predicted_same_intervals_per_s),
            rate(k.predicted_run_per_s),
            rate(k.predicted_constant_period_per_s),
            k.measured_over_predicted.map_or("-".to_owned(), |r| format!("{r:.3}"))
        ),
        (None, why) => stdout_line!(
            "  kick of {} m: no decay rate measured: {}",
            k.metres,
            why.as_deref().unwrap_or("no reason recorded")
        ),
    }
}

pub(crate) fn print_growth_rate(g: &scenario::replay::GrowthRate) {
    stdout_line!(
        "  growth rate under these {} intervals, repeated: closed loop {:.3} /s (observer on the nominal period instead: {:.3} /s), the observer's own error {:.1} /s; negative is stable",
        g.intervals, g.configured_per_s, g.nominal_interval_per_s, g.observer_per_s
    );
}
