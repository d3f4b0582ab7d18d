//! The scenario's schedules as `Env` applies them: in each period, the shaft speed and the
//! external force are those of `Episode::shaft_speed_at` and `Episode::external_force_at` at the
//! period's start, the one implementation of the schedules.

use valveless_env::env::Env;
use valveless_env::plant::Command;
use valveless_env::scenario::{ForcePulse, Scenario};

#[test]
fn every_period_runs_at_the_scheduled_shaft_speed_and_force() {
    let mut episode = Scenario::builtin("motor-speed-step").unwrap().sample(1).unwrap();
    // A pulse that starts and ends off the period grid, and one on it.
    episode.force_pulses = vec![
        ForcePulse {
            start_s: 1.01,
            duration_s: 0.5,
            force_n: 300.0,
        },
        ForcePulse {
            start_s: 2.0,
            duration_s: 0.2,
            force_n: -150.0,
        },
    ];
    let mut env = Env::new(episode.clone());
    let period_s = env.period_s();
    let (mut speeds, mut pushed) = (Vec::new(), 0);
    while !env.step(&Command::default()).unwrap().finished {
        let start_s = (env.observation().period - 1) as f64 * period_s;
        let plant = env.plant();
        assert_eq!(
            plant.shaft_speed_rpm(),
            episode.shaft_speed_at(start_s),
            "t = {start_s}"
        );
        assert_eq!(
            plant.external_force_n(),
            episode.external_force_at(start_s),
            "t = {start_s}"
        );
        speeds.push(plant.shaft_speed_rpm());
        pushed += usize::from(plant.external_force_n() != 0.0);
    }
    // Fig. 7.12: 800 rpm, then 1200 rpm from 40 s on, starting in the period at 40 s exactly.
    let step = speeds.iter().position(|&s| s == 1200.0).unwrap();
    assert_eq!(step, 2000, "the period starting at 40 s");
    assert!(speeds[..step].iter().all(|&s| s == 800.0));
    // 0.5 s from 1.01 s covers the periods starting at 1.02 … 1.50 s; 0.2 s from 2.0 s ten.
    assert_eq!(pushed, 25 + 10);
}
