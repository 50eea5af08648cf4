//! The plant's default integration step is fine enough: each preset's run with the
//! default RK4 sub-steps matches the run with sixteen times as many to far below
//! anything the project reports (tracking errors of 1e-7 to 1e-2 m). Measured on
//! `paper`: 4.6e-10 m for one sub-step and 3.6e-10 m for two against sixteen, the
//! closed loop's own rounding noise, which the high-gain observer amplifies.

use scenario::config::preset;
use scenario::sim::simulate;
use scenario::validate::validate;

fn positions(name: &str, substeps_scale: u32) -> Vec<[f64; 3]> {
    let mut config = preset(name).expect("preset");
    config.plant.substeps *= substeps_scale;
    let scenario = validate(config, false).expect("valid");
    let result = simulate(&scenario).expect("runs");
    result.rows.iter().map(|r| r.position).collect()
}

#[test]
fn the_default_sub_steps_match_sixteen_times_as_many() {
    for name in scenario::config::flyable_presets() {
        let coarse = positions(name, 1);
        let fine = positions(name, 16);
        assert_eq!(coarse.len(), fine.len(), "{name}");
        let worst = coarse
            .iter()
            .zip(&fine)
            .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
            .fold(0.0f64, f64::max);
        assert!(
            worst < 1e-8,
            "{name}: {worst:e} m between the default and 16x the sub-steps"
        );
    }
}
