//! From the bus back to the simulation, end to end: `valveless-plant` runs a short excitation
//! on a plant drawn away from the testbed preset (a mass, β scale, friction, pump lag and delay
//! nobody tells the identification) on the `identify-excitation` scenario, `valveless-controller` closes the loop with `pd` over UDP
//! on 127.0.0.1 and logs the bus, and `valveless identify --log` recovers the plant from the log
//! alone. The identified preset then replays a second, held-out run (a two-sine over the same
//! bus) within 1.5× the replay error of the true parameters.
//!
//! The deployed binaries are those of the same build (`cargo nextest run --workspace` builds
//! them beside this test). The plant runs in real time: the built-in `identify-excitation`
//! takes its 54 s; a shorter record (22 s of the same parts was tried) trades the pump lag
//! against a period of delay and misses the held-out bound.

mod drawn_rig;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use valveless_bench::identify::recording::Recording;
use valveless_bench::identify::{bus_log, replay};
use valveless_env::config;
use valveless_env::scenario::Scenario;

/// The held-out run: the §7.2 two-sine, faster half only.
const TWO_SINE: &str = r#"
name = "held-out-two-sine"
description = "Two-sine tracking on the drawn rig"
thesis = "Figs. 7.9–7.11"
preset = "testbed"
control_rate_hz = 50.0
duration_s = 12.0
initial_position_m = 0.25

[reference]
kind = "two-sine"
center_m = 0.25
amplitude_m = 0.08
first_frequency_hz = 0.15
second_frequency_hz = 0.35
switch_s = 6.0
"#;

const SEED: u64 = 5;

/// A binary of the workspace build, beside this test's executable.
fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(Path::parent).unwrap();
    let path = dir.join(name);
    assert!(
        path.is_file(),
        "{} is missing: build the workspace first (cargo nextest run --workspace --release builds it)",
        path.display()
    );
    path
}

fn scratch() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("valveless-identify-udp-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `scenario` (a file holding the rig) on the plant and `pd` against its reference on the
/// controller over UDP on loopback; the controller's bus log.
fn run_over_udp(dir: &Path, scenario: &Path, reference: &Path, ports: (u16, u16), seconds: f64) -> PathBuf {
    let log = dir.join(format!("{}.log", scenario.file_stem().unwrap().to_string_lossy()));
    let (plant_port, controller_port) = ports;
    let mut plant = Command::new(binary("valveless-plant"))
        .args(["--scenario", scenario.to_str().unwrap(), "--seed", &SEED.to_string()])
        .args([
            "--bus",
            &format!("udp:127.0.0.1:{plant_port}=127.0.0.1:{controller_port}"),
        ])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let controller = Command::new(binary("valveless-controller"))
        .args(["--controller", "pd", "--seed", &SEED.to_string()])
        .args(["--reference", &format!("scenario:{}", reference.display())])
        .args([
            "--bus",
            &format!("udp:127.0.0.1:{controller_port}=127.0.0.1:{plant_port}"),
        ])
        .args([
            "--duration",
            &format!("{}", seconds + 2.0),
            "--log",
            log.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(controller.success(), "valveless-controller: {controller}");
    assert!(plant.wait().unwrap().success(), "valveless-plant");
    log
}

#[test]
fn a_rig_nobody_described_is_identified_from_its_bus_log_and_replays_a_held_out_run() {
    let dir = scratch();
    let write = |name: &str, text: String| {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    let excitation_text = Scenario::builtin_text("identify-excitation").unwrap();
    let excitation = write("excitation.toml", excitation_text.to_owned());
    let rig = write("rig.toml", excitation_text.to_owned() + drawn_rig::RANDOMIZE);
    let two_sine = write("two-sine.toml", TWO_SINE.to_owned());
    let rig_two_sine = write("rig-two-sine.toml", TWO_SINE.to_owned() + drawn_rig::RANDOMIZE);
    let truth = Scenario::from_file(&rig).unwrap().sample(SEED).unwrap().params;
    assert_eq!(
        truth,
        Scenario::from_file(&rig_two_sine).unwrap().sample(SEED).unwrap().params,
        "one rig in both runs"
    );
    let testbed = config::preset("testbed").unwrap();

    let log = run_over_udp(&dir, &rig, &excitation, (23110, 23111), 54.0);
    let out = dir.join("my-rig.toml");
    let identify = Command::new(binary("valveless"))
        .args([
            "identify",
            "--log",
            log.to_str().unwrap(),
            "--preset",
            "testbed",
            "--json",
        ])
        .args(["--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&identify.stdout);
    assert!(
        identify.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&identify.stderr)
    );
    let json: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let value = |name: &str| {
        json["parameters"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == name)
            .and_then(|p| p["value"].as_f64())
            .unwrap()
    };
    let off = |name: &str, truth: f64| (value(name) - truth).abs() / truth;
    let mass = off("moving_mass_kg", truth.load.moving_mass_kg());
    let beta = off(
        "bulk_modulus_scale",
        truth.fluid.bulk_modulus_pa / testbed.fluid.bulk_modulus_pa,
    );
    let tau = off("pump_time_constant_s", truth.pump.time_constant_s);
    let friction = off(
        "friction_scale",
        truth.friction.coulomb_friction_n / testbed.friction.coulomb_friction_n,
    );
    assert!(mass < 0.05, "mass off by {mass:.3}: {stdout}");
    assert!(beta < 0.15, "β scale off by {beta:.3}: {stdout}");
    assert!(tau < 0.15, "τ_p off by {tau:.3}: {stdout}");
    assert!(friction < 0.25, "friction off by {friction:.3}: {stdout}");
    assert_eq!(
        value("delay_periods"),
        f64::from(truth.sensors.delay_periods),
        "{stdout}"
    );

    // The held-out run: the identified preset replays it within 1.5× the truth's error.
    let identified = config::load_preset_file(&out).unwrap();
    let held_out = run_over_udp(&dir, &rig_two_sine, &two_sine, (23112, 23113), 12.0);
    let recording: Recording =
        bus_log::recording_from_candump(&std::fs::read_to_string(&held_out).unwrap(), "two-sine.log").unwrap();
    let with_truth = replay::replay_with(&recording, &truth);
    let with_identified = replay::replay_with(&recording, &identified);
    let (t, i) = (with_truth.rms_position_m(), with_identified.rms_position_m());
    assert!(
        i <= 1.5 * t,
        "held-out position replay error {:.3} mm, the truth's {:.3} mm",
        i * 1e3,
        t * 1e3
    );
    let (t, i) = (with_truth.rms_pressure_a_pa(), with_identified.rms_pressure_a_pa());
    assert!(
        i <= 1.5 * t,
        "held-out p_a replay error {:.3} bar, the truth's {:.3} bar",
        i * 1e-5,
        t * 1e-5
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
