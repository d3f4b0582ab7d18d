//! The one rule for commands entering a simulation (`Command::check_finite`, applied by
//! `Env::step`): a non-finite entry is an error naming the entry and its value, nothing is
//! stepped, and the environment steps on with a valid command; finite values out of range
//! saturate instead.

use valveless_env::env::Env;
use valveless_env::error::EnvError;
use valveless_env::plant::Command;
use valveless_env::scenario::Scenario;

fn env() -> Env {
    Env::new(Scenario::builtin("extend-retract").unwrap().sample(1).unwrap())
}

#[test]
fn a_non_finite_command_entry_is_refused_by_name_and_value_and_nothing_steps() {
    let mut env = env();
    let cases = [
        (
            "pump_current_ma",
            Command {
                pump_current_ma: f64::NAN,
                ..Command::default()
            },
        ),
        (
            "valve_a",
            Command {
                valve_a: f64::INFINITY,
                ..Command::default()
            },
        ),
        (
            "valve_b",
            Command {
                valve_b: f64::NEG_INFINITY,
                ..Command::default()
            },
        ),
    ];
    for (name, command) in cases {
        let before = *env.observation();
        let error = env.step(&command).unwrap_err();
        match &error {
            EnvError::InvalidInput { field, value, .. } => {
                assert_eq!(*field, name);
                assert!(!value.is_finite());
            }
            other => panic!("{other:?}"),
        }
        let message = error.to_string();
        assert!(message.contains(name), "{message}");
        assert_eq!(env.observation().period, before.period, "nothing stepped");
    }
    let step = env
        .step(&Command {
            pump_current_ma: 900.0,
            ..Command::default()
        })
        .unwrap();
    assert_eq!(step.observation.period, 1);
}

#[test]
fn finite_commands_out_of_range_saturate_rather_than_fail() {
    let (mut huge, mut full) = (env(), env());
    let a = huge
        .step(&Command {
            pump_current_ma: 1e12,
            valve_a: 5.0,
            valve_b: -3.0,
        })
        .unwrap();
    let max_ma = full.plant().params().pump.max_current_ma;
    let b = full
        .step(&Command {
            pump_current_ma: max_ma,
            valve_a: 1.0,
            valve_b: 0.0,
        })
        .unwrap();
    assert_eq!(a.observation.measurement, b.observation.measurement);
}
