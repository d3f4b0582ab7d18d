//! End to end: the two real binaries, `valveless-controller` and `valveless-plant`, closing the
//! loop over CAN-over-UDP on 127.0.0.1 in real time (DESIGN §7). Each test runs a few seconds
//! of the `step` scenario (15 s at most) on free ports of its own; one runs over slcan on a
//! pair of pseudo-terminals joined like a null-modem cable.

use serde_json::Value;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use valveless_deploy::candump::parse_line;
use valveless_deploy::messages::{ControllerState, Decoder, Message, NodeIds, SafeReason};

const CONTROLLER: &str = env!("CARGO_BIN_EXE_valveless-controller");
const PLANT: &str = env!("CARGO_BIN_EXE_valveless-plant");
/// The step scenario's control period [s].
const PERIOD_S: f64 = 0.02;

/// A scratch directory of one test.
fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("valveless-e2e-{test}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The `--bus` of the plant and of the controller, joined over two free ports.
fn buses() -> (String, String) {
    let (p, c) = (free_port(), free_port());
    (
        format!("udp:127.0.0.1:{p}=127.0.0.1:{c}"),
        format!("udp:127.0.0.1:{c}=127.0.0.1:{p}"),
    )
}

fn spawn(binary: &str, args: &[&str]) -> Child {
    Command::new(binary)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits for `child` (killing it after `limit`) and parses its `--json` summary.
fn summary(child: Child, limit: Duration) -> Value {
    let started = Instant::now();
    let mut child = child;
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > limit {
            child.kill().unwrap();
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}\nstderr:\n{stderr}", out.status);
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}\nstderr:\n{stderr}", String::from_utf8_lossy(&out.stdout)))
}

/// Sends SIGTERM to `child`.
fn terminate(child: &Child) {
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
}

/// The plant on `step` (seed 1) for `duration_s`, with `faults` and `extra` arguments.
fn plant(bus: &str, duration_s: f64, faults: &str, extra: &[&str]) -> Child {
    let duration = duration_s.to_string();
    let mut args = vec![
        "--scenario",
        "step",
        "--seed",
        "1",
        "--bus",
        bus,
        "--duration",
        &duration,
        "--faults",
        faults,
        "--wait-s",
        "20",
        "--json",
    ];
    args.extend_from_slice(extra);
    spawn(PLANT, &args)
}

/// `pd` on the `step` reference for `duration_s`, with `extra` arguments.
fn controller(bus: &str, duration_s: f64, extra: &[&str]) -> Child {
    let duration = duration_s.to_string();
    let mut args = vec![
        "--controller",
        "pd",
        "--reference",
        "scenario:step",
        "--seed",
        "1",
        "--bus",
        bus,
        "--duration",
        &duration,
        "--json",
    ];
    args.extend_from_slice(extra);
    spawn(CONTROLLER, &args)
}

/// (`key`, reason) of each entry of the summary's list `list`.
fn with_reasons(summary: &Value, list: &str, key: &str) -> Vec<(String, String)> {
    summary[list]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e[key].as_str().unwrap().to_owned(),
                e["reason"].as_str().unwrap().to_owned(),
            )
        })
        .collect()
}

/// (state, reason) of each heartbeat change the plant heard.
fn heartbeat(plant: &Value) -> Vec<(String, String)> {
    with_reasons(plant, "heartbeat", "state")
}

/// (to, reason) of each of the controller's transitions.
fn transitions(controller: &Value) -> Vec<(String, String)> {
    with_reasons(controller, "transitions", "to")
}

fn pair(names: &[(&str, &str)]) -> Vec<(String, String)> {
    names.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect()
}

/// The benchmark's RMS tracking error of `controller` on `step`, seed 1, over its first
/// `duration_s` [m] (the reference and the episode are those of the whole scenario).
fn benchmark_rms_m(controller: &str, duration_s: f64) -> f64 {
    let suite = valveless_bench::suite::Suite::load("thesis-v1").unwrap();
    let mut step = suite.scenario("step").unwrap().scenario.clone();
    step.duration_s = duration_s;
    let (result, _) = valveless_bench::bench::run_scenario("step", &step, controller, 1);
    assert!(!result.failed, "{result:?}");
    result.metrics.rms_error_m
}

#[test]
fn the_top_of_a_leaderboard_tracks_the_step_within_10_percent_of_the_benchmark() {
    // A results file ranking `p` and `pd` on the step (seed 1), as `valveless bench --json` writes.
    let dir = scratch("leaderboard");
    let suite = valveless_bench::suite::Suite::load("thesis-v1").unwrap();
    let step = suite.scenario("step").unwrap();
    let runs: Vec<_> = ["p", "pd"]
        .iter()
        .map(|c| valveless_bench::bench::run_scenario("step", &step.scenario, c, 1).0)
        .collect();
    let leaderboard = valveless_bench::bench::rank_with(&runs, &["step".into()]);
    let top = leaderboard[0].controller.clone();
    let results = valveless_bench::bench::Results {
        schema: valveless_bench::bench::RESULTS_SCHEMA.into(),
        tool_version: "test".into(),
        suite: suite.info(),
        seeds: vec![1],
        presets: vec![("step".into(), "testbed".into())],
        runs,
        leaderboard,
        wall_time_s: 0.0,
    };
    let file = dir.join("results.json");
    std::fs::write(&file, serde_json::to_string(&results).unwrap()).unwrap();

    let (plant_bus, controller_bus) = buses();
    // The whole 15 s episode; the controller outlives it and goes safe when the plant stops.
    let p = plant(&plant_bus, 15.0, "", &[]);
    let c = spawn(
        CONTROLLER,
        &[
            "--from-leaderboard",
            file.to_str().unwrap(),
            "--reference",
            "scenario:step",
            "--bus",
            &controller_bus,
            "--duration",
            "16",
            "--json",
        ],
    );
    let (p, c) = (summary(p, Duration::from_secs(40)), summary(c, Duration::from_secs(40)));
    assert_eq!(c["controller"], top.as_str());
    assert_eq!(p["periods"], 750, "the whole episode");
    assert!(p["failure"].is_null(), "{}", p["failure"]);
    let (deployed, benchmark) = (p["rms_error_m"].as_f64().unwrap(), benchmark_rms_m(&top, 15.0));
    println!(
        "{top}: deployed RMS {:.4} mm, benchmark {:.4} mm; held periods {}, late periods {}",
        deployed * 1e3,
        benchmark * 1e3,
        p["held_periods"],
        p["late_periods"]
    );
    assert!(
        (deployed - benchmark).abs() <= 0.1 * benchmark,
        "deployed {deployed} m vs benchmark {benchmark} m"
    );
    assert_eq!(p["nonzero_pump_outside_run"], 0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn dropped_frames_are_counted_and_each_trip_is_a_sensor_timeout_that_recovers() {
    let (plant_bus, controller_bus) = buses();
    let p = plant(&plant_bus, 7.0, "drop=0.05", &[]);
    let c = controller(&controller_bus, 6.0, &[]);
    let (p, c) = (summary(p, Duration::from_secs(30)), summary(c, Duration::from_secs(30)));
    let dropped = p["injected"]["dropped"].as_u64().unwrap();
    let counter = c["faults"]["counter"].as_u64().unwrap();
    // The frame after a lost one skips an alive counter: rejected and counted.
    assert!(
        dropped > 20 && counter > 0 && counter <= dropped,
        "dropped {dropped}, counter faults {counter}"
    );
    assert_eq!(
        (c["faults"]["crc"].as_u64(), c["faults"]["range"].as_u64()),
        (Some(0), Some(0))
    );
    let t = transitions(&c);
    assert_eq!(t.first(), Some(&("run".to_string(), "none".to_string())));
    assert_eq!(t.last(), Some(&("safe".to_string(), "shutdown".to_string())));
    for (to, reason) in &t[1..t.len() - 1] {
        assert!(
            (to == "safe" && reason == "sensor_timeout") || (to == "run" && reason == "none"),
            "{t:?}"
        );
    }
    assert!(c["run_ticks"].as_u64().unwrap() > 100, "{}", c["run_ticks"]);
    assert_eq!(p["nonzero_pump_outside_run"], 0, "the safe command in every safe tick");
}

#[test]
fn with_a_counter_tolerance_of_two_a_single_lost_frame_is_counted_lost_not_rejected() {
    let dir = scratch("counter-delta");
    let config = dir.join("deploy.toml");
    std::fs::write(&config, "[safety]\nmax_counter_delta = 2\n").unwrap();
    let (plant_bus, controller_bus) = buses();
    let p = plant(&plant_bus, 5.0, "drop=0.05", &[]);
    // The controller outlives the plant, so it sees every frame the plant sent.
    let c = controller(&controller_bus, 6.5, &["--config", config.to_str().unwrap()]);
    let (p, c) = (summary(p, Duration::from_secs(30)), summary(c, Duration::from_secs(30)));
    let dropped = p["injected"]["dropped"].as_u64().unwrap();
    let (lost, counter) = (
        c["frames_lost"].as_u64().unwrap(),
        c["faults"]["counter"].as_u64().unwrap(),
    );
    // Only two or more losses in a row of one message (p ≈ 0.05² per frame) still skip too far;
    // a loss among the last frames of a message is followed by none that would count it.
    assert!(dropped > 20, "{dropped}");
    assert!(
        lost + 2 * counter <= dropped && lost + 4 * counter + 3 >= dropped,
        "dropped {dropped}: {lost} counted lost, {counter} rejected"
    );
    assert!(counter * 5 < lost, "{counter} rejected against {lost} lost");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_supervisor_on_the_bus_sets_the_reference_and_the_step_tracks_as_in_the_benchmark() {
    // The plant also sends the step's reference as PositionSetpoint frames; the controller
    // tracks the latest set-point (`--reference can`) and monitors it as an input.
    let (plant_bus, controller_bus) = buses();
    let p = plant(&plant_bus, 8.0, "", &["--setpoints"]);
    let c = spawn(
        CONTROLLER,
        &[
            "--controller",
            "pd",
            "--reference",
            "can",
            "--bus",
            &controller_bus,
            "--duration",
            "9",
            "--json",
        ],
    );
    let (p, c) = (summary(p, Duration::from_secs(30)), summary(c, Duration::from_secs(30)));
    assert_eq!(p["periods"], 400);
    assert_eq!(
        transitions(&c),
        pair(&[("run", "none"), ("safe", "sensor_timeout"), ("safe", "shutdown")])
    );
    assert_eq!(
        c["transitions"][1]["input"], "position",
        "the plant stopped: its first input times out"
    );
    let (deployed, benchmark) = (p["rms_error_m"].as_f64().unwrap(), benchmark_rms_m("pd", 8.0));
    assert!(
        (deployed - benchmark).abs() <= 0.1 * benchmark,
        "deployed {deployed} m vs benchmark {benchmark} m"
    );
    assert_eq!(p["nonzero_pump_outside_run"], 0);
}

#[test]
fn corrupted_frames_are_rejected_counted_and_trip_safe_when_they_persist() {
    // Sparse corruption: every corrupted frame fails its CRC, and only it: the next frame of its
    // message may step its counter past the rejected one; the loop runs on.
    let (plant_bus, controller_bus) = buses();
    let p = plant(&plant_bus, 5.0, "corrupt=0.02", &[]);
    // The controller outlives the plant, so it sees every frame the plant sent.
    let c = controller(&controller_bus, 6.5, &[]);
    let (p, c) = (summary(p, Duration::from_secs(30)), summary(c, Duration::from_secs(30)));
    let corrupted = p["injected"]["corrupted"].as_u64().unwrap();
    let f = &c["faults"];
    assert!(corrupted > 5, "{corrupted}");
    assert_eq!(f["crc"].as_u64(), Some(corrupted), "each corrupted frame fails its CRC");
    assert_eq!(f["counter"], 0, "a corrupted frame costs one rejection, not two");
    assert_eq!(c["frames_lost"], 0, "and is not counted lost");
    let heard = p["last_status"]["crc_faults"].as_u64().unwrap();
    assert!(heard > 0 && heard <= corrupted, "the heartbeat counts them: {heard}");
    assert_eq!(transitions(&c)[0], ("run".to_string(), "none".to_string()));

    // Persistent corruption: F rejections of one message in a row send it safe. With the
    // default F = T = 3 they coincide with the timeout (one frame per period) and a frame's
    // jitter decides which names the trip; F = 2 trips a period before the timeout.
    let dir = scratch("corrupted");
    let config = dir.join("deploy.toml");
    std::fs::write(&config, "[safety]\nfault_limit = 2\n").unwrap();
    let (plant_bus, controller_bus) = buses();
    let p = plant(&plant_bus, 4.0, "corrupt=0.6", &[]);
    let c = controller(&controller_bus, 3.0, &["--config", config.to_str().unwrap()]);
    let (p, c) = (summary(p, Duration::from_secs(30)), summary(c, Duration::from_secs(30)));
    let t = transitions(&c);
    assert_eq!(&t[..2], pair(&[("run", "none"), ("safe", "frame_faults")]), "{t:?}");
    assert!(
        heartbeat(&p).contains(&("safe".into(), "frame_faults".into())),
        "{:?}",
        heartbeat(&p)
    );
    assert_eq!(p["nonzero_pump_outside_run"], 0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn delayed_frames_are_late_but_valid_and_do_not_trip_the_timeout() {
    let (plant_bus, controller_bus) = buses();
    let p = plant(&plant_bus, 5.0, "delay-ms=30", &[]);
    let c = controller(&controller_bus, 4.0, &[]);
    let (p, c) = (summary(p, Duration::from_secs(30)), summary(c, Duration::from_secs(30)));
    assert_eq!(transitions(&c), pair(&[("run", "none"), ("safe", "shutdown")]));
    let f = &c["faults"];
    assert_eq!(
        (f["crc"].as_u64(), f["counter"].as_u64(), f["timeouts"].as_u64()),
        (Some(0), Some(0), Some(0))
    );
    assert!(p["failure"].is_null());
}

#[test]
fn a_stalled_plant_sends_the_controller_safe_within_a_period_of_the_timeout_and_it_recovers() {
    let (plant_bus, controller_bus) = buses();
    let p = plant(&plant_bus, 5.0, "stall-at-s=2,stall-for-s=1", &[]);
    let c = controller(&controller_bus, 4.5, &[]);
    let (p, c) = (summary(p, Duration::from_secs(30)), summary(c, Duration::from_secs(30)));
    let beats = p["heartbeat"].as_array().unwrap();
    let states: Vec<(String, String)> = heartbeat(&p);
    assert_eq!(
        &states[..4],
        pair(&[
            ("init", "none"),
            ("run", "none"),
            ("safe", "sensor_timeout"),
            ("run", "none")
        ]),
        "{states:?}"
    );
    // The last frames left one period before the stall; the timeout expires three periods after
    // them, and the safe heartbeat must come within the period that follows.
    let stall = p["stall_wall_s"].as_f64().unwrap();
    let safe = beats[2]["wall_s"].as_f64().unwrap();
    let after = safe - stall;
    println!("safe heartbeat {:.1} ms after the stall", after * 1e3);
    assert!(
        after > 2.0 * PERIOD_S - 0.005 && after <= 3.0 * PERIOD_S + 0.005,
        "{after} s"
    );
    // Recovery: the frames return at plant time 3 s; the first skips its counter, then a run of
    // ten valid frames.
    let back = beats[3]["plant_time_s"].as_f64().unwrap();
    assert!(
        (3.0 + 10.0 * PERIOD_S..3.5).contains(&back),
        "back in run at plant time {back} s"
    );
    assert_eq!(p["nonzero_pump_outside_run"], 0);
    assert_eq!(c["faults"]["timeouts"], 3, "the three sensor messages, once each");
}

#[test]
fn a_killed_plant_sends_the_controller_safe() {
    let (plant_bus, controller_bus) = buses();
    let mut p = plant(&plant_bus, 10.0, "", &[]);
    let spawned = Instant::now();
    let c = controller(&controller_bus, 3.0, &[]);
    std::thread::sleep(Duration::from_millis(1500));
    p.kill().unwrap();
    let killed_s = spawned.elapsed().as_secs_f64();
    p.wait().unwrap();
    let c = summary(c, Duration::from_secs(30));
    let t = c["transitions"].as_array().unwrap();
    let safe = t.iter().find(|t| t["to"] == "safe").unwrap_or_else(|| panic!("{t:?}"));
    assert!(
        safe["reason"] == "sensor_timeout" || safe["reason"] == "transport_loss",
        "{safe}"
    );
    let after = safe["time_s"].as_f64().unwrap() - killed_s;
    assert!(after < 4.0 * PERIOD_S + 0.02, "safe {after} s after the kill");
    assert_eq!(
        transitions(&c).last(),
        Some(&("safe".to_string(), "shutdown".to_string()))
    );
}

/// The controller's frames in a candump log, decoded.
fn decoded_log(path: &Path) -> Vec<Message> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut decoder = Decoder::new(NodeIds::default());
    text.lines()
        .map(|line| parse_line(line).unwrap())
        .filter_map(|l| decoder.decode(&l.frame).ok())
        .collect()
}

#[test]
fn sigterm_sends_the_safe_command_as_the_last_frames_flushes_the_log_and_exits_0() {
    let dir = scratch("sigterm");
    let config = dir.join("deploy.toml");
    std::fs::write(&config, "[safe_state]\nvalve_a = 0.2\nvalve_b = 0.35\n").unwrap();
    let log = dir.join("bus.log");
    let (plant_bus, controller_bus) = buses();
    let p = plant(&plant_bus, 4.0, "", &[]);
    let c = controller(
        &controller_bus,
        60.0,
        &["--config", config.to_str().unwrap(), "--log", log.to_str().unwrap()],
    );
    std::thread::sleep(Duration::from_millis(2000));
    terminate(&c);
    let (c, p) = (summary(c, Duration::from_secs(10)), summary(p, Duration::from_secs(30)));
    assert_eq!(transitions(&c), pair(&[("run", "none"), ("safe", "shutdown")]));
    let messages = decoded_log(&log);
    let n = messages.len();
    assert!(n > 100, "{n} frames logged");
    // The last three frames of the log are the controller's last tick: the safe command and a
    // heartbeat in safe(shutdown).
    assert_eq!(messages[n - 3], Message::PumpCommand { pump_current_ma: 0.0 });
    let Message::ValveCommand { valve_a, valve_b } = messages[n - 2] else {
        panic!("{:?}", messages[n - 2]);
    };
    assert!(
        (valve_a - 0.2).abs() < 1e-4 && (valve_b - 0.35).abs() < 1e-4,
        "{valve_a} {valve_b}"
    );
    let Message::Status(status) = messages[n - 1] else {
        panic!("{:?}", messages[n - 1]);
    };
    assert_eq!(
        (status.state, status.reason),
        (ControllerState::Safe, SafeReason::Shutdown)
    );
    // The plant held that command to its end.
    let held = &p["last_command"];
    assert_eq!(held["pump_current_ma"], 0.0);
    assert!((held["valve_a"].as_f64().unwrap() - 0.2).abs() < 1e-4);
    assert_eq!(p["last_status"]["reason"], "shutdown");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn over_slcan_on_a_pty_pair_the_step_tracks_within_10_percent_of_the_benchmark() {
    let modem = valveless_deploy::bus::slcan::NullModem::new().unwrap();
    let [controller_end, plant_end] = modem.paths();
    let p = plant(&format!("slcan:{plant_end}"), 6.0, "", &[]);
    let c = controller(&format!("slcan:{controller_end}"), 7.0, &[]);
    let (p, c) = (summary(p, Duration::from_secs(30)), summary(c, Duration::from_secs(30)));
    assert_eq!(p["periods"], 300);
    let (deployed, benchmark) = (p["rms_error_m"].as_f64().unwrap(), benchmark_rms_m("pd", 6.0));
    println!(
        "slcan: deployed RMS {:.4} mm, benchmark {:.4} mm",
        deployed * 1e3,
        benchmark * 1e3
    );
    assert!(
        (deployed - benchmark).abs() <= 0.1 * benchmark,
        "deployed {deployed} m vs benchmark {benchmark} m"
    );
    let f = &c["faults"];
    assert_eq!(
        (f["crc"].as_u64(), f["counter"].as_u64()),
        (Some(0), Some(0)),
        "a clean line: {f}"
    );
    assert_eq!(c["malformed_input"], 0);
}

/// Runs `binary` with `args` to its end (at most 20 s): exit code and stderr.
fn refused(binary: &str, args: &[&str]) -> (Option<i32>, String) {
    let child = spawn(binary, args);
    let started = Instant::now();
    let mut child = child;
    while child.try_wait().unwrap().is_none() {
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "{binary} {args:?} did not end"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn durations_past_their_bounds_and_the_memory_bus_are_refused_with_exit_2_not_a_panic() {
    let (plant_bus, controller_bus) = buses();
    let base = [
        "--controller",
        "pd",
        "--reference",
        "scenario:step",
        "--bus",
        &controller_bus,
    ];
    for duration in ["1e300", "1e19", "inf", "0", "-3"] {
        let flag = format!("--duration={duration}");
        let (code, stderr) = refused(CONTROLLER, &[&base[..], &[&flag]].concat());
        assert_eq!(code, Some(2), "--duration {duration}: {stderr}");
        assert!(
            stderr.contains("must be a positive number of seconds up to 31536000 (a year"),
            "{stderr}"
        );
    }
    let plant_base = ["--scenario", "step", "--bus", &plant_bus];
    for (flag, value, bound) in [
        ("--wait-s", "1e300", "up to 86400 (a day)"),
        ("--wait-s", "1e19", "up to 86400 (a day)"),
        ("--duration", "1e19", "up to 3600 (an hour"),
    ] {
        let (code, stderr) = refused(PLANT, &[&plant_base[..], &[flag, value]].concat());
        assert_eq!(code, Some(2), "{flag} {value}: {stderr}");
        assert!(
            stderr.contains(&format!("{flag} {value}: must be")) && stderr.contains(bound),
            "{stderr}"
        );
    }
    let (code, stderr) = refused(
        CONTROLLER,
        &[
            "--controller",
            "pd",
            "--reference",
            "scenario:step",
            "--bus",
            "memory:x",
        ],
    );
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("this process has no peer on it"), "{stderr}");
    let (code, stderr) = refused(PLANT, &["--scenario", "step", "--bus", "memory"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("this process has no peer on it"), "{stderr}");
    // A safety setting that would switch the timeout off.
    let dir = scratch("bounds");
    let config = dir.join("deploy.toml");
    std::fs::write(&config, "[safety]\nsensor_timeout_periods = 100000\n").unwrap();
    let (code, stderr) = refused(
        CONTROLLER,
        &[&base[..], &["--config", config.to_str().unwrap()]].concat(),
    );
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("safety.sensor_timeout_periods = 100000: must be 1…50 periods"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Sends `signal` (e.g. `-STOP`) to `child`.
fn signal(child: &Child, signal: &str) {
    let status = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
}

/// (state, reason) of each change of the plant's pump driver.
fn driver(plant: &Value) -> Vec<(String, String)> {
    with_reasons(plant, "driver", "state")
}

#[test]
fn a_killed_controller_leaves_the_pump_driver_in_its_own_safe_state_within_the_timeout() {
    let dir = scratch("killed-controller");
    let config = dir.join("deploy.toml");
    std::fs::write(&config, "[safe_state]\nvalve_a = 0.3\nvalve_b = 0.1\n").unwrap();
    let (plant_bus, controller_bus) = buses();
    let p = plant(&plant_bus, 5.0, "", &["--config", config.to_str().unwrap()]);
    let mut c = controller(&controller_bus, 30.0, &[]);
    let spawned = Instant::now();
    std::thread::sleep(Duration::from_millis(2500));
    c.kill().unwrap();
    let killed_s = spawned.elapsed().as_secs_f64();
    c.wait().unwrap();
    let p = summary(p, Duration::from_secs(30));
    assert_eq!(driver(&p), pair(&[("safe", "command_timeout")]), "{}", p["driver"]);
    assert_eq!(
        (p["driver_state"].as_str(), p["driver_reason"].as_str()),
        (Some("safe"), Some("command_timeout"))
    );
    // The plant started about when the controller did; the driver took over within the three
    // periods of the timeout and the one it is checked in (plus the test's own timing).
    let safe_wall = p["driver"][0]["wall_s"].as_f64().unwrap();
    let after = safe_wall - killed_s;
    println!("pump driver safe {:.1} ms after the kill", after * 1e3);
    assert!(after > 0.0 && after < 4.0 * PERIOD_S + 0.1, "{after} s");
    // It holds 0 mA and its own valve openings to the end, whatever the last command said.
    let applied = &p["applied_command"];
    assert_eq!(applied["pump_current_ma"], 0.0);
    assert_eq!(
        (applied["valve_a"].as_f64(), applied["valve_b"].as_f64()),
        (Some(0.3), Some(0.1))
    );
    assert!(
        p["driver_safe_periods"].as_u64().unwrap() > 50,
        "{}",
        p["driver_safe_periods"]
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The pair on the step (the plant for 6 s, the controller for 5 s) with the plant (or the
/// controller) stopped by SIGSTOP from 2 s to 3 s: their summaries, plant's first.
fn one_stopped_for_a_second(stop_the_plant: bool) -> (Value, Value) {
    let (plant_bus, controller_bus) = buses();
    let p = plant(&plant_bus, 6.0, "", &[]);
    let c = controller(&controller_bus, 5.0, &[]);
    let stopped = if stop_the_plant { &p } else { &c };
    std::thread::sleep(Duration::from_millis(2000));
    signal(stopped, "-STOP");
    std::thread::sleep(Duration::from_millis(1000));
    signal(stopped, "-CONT");
    (summary(p, Duration::from_secs(30)), summary(c, Duration::from_secs(30)))
}

#[test]
fn a_stopped_controller_re_enters_through_init_and_the_driver_follows_again_after_a_valid_run() {
    let (p, c) = one_stopped_for_a_second(false);
    let t = transitions(&c);
    assert_eq!(
        &t[..3],
        pair(&[("run", "none"), ("init", "controller_stall"), ("run", "none")]),
        "{t:?}"
    );
    assert_eq!(c["stalls"], 1);
    assert!(c["deadline_misses"].as_u64().unwrap() >= 40, "{}", c["deadline_misses"]);
    // Back in run only after fresh frames spanned ten periods, the controller reset.
    let (stalled, back) = (
        c["transitions"][1]["tick"].as_u64().unwrap(),
        c["transitions"][2]["tick"].as_u64().unwrap(),
    );
    assert!(back >= stalled + 9, "stall at tick {stalled}, run at {back}");
    assert!(
        heartbeat(&p).contains(&("init".into(), "controller_stall".into())),
        "{:?}",
        heartbeat(&p)
    );
    // The pump driver saw no command for the stop: its own safe state, then the controller's
    // commands again after ten periods of them.
    assert_eq!(
        &driver(&p)[..2],
        pair(&[("safe", "command_timeout"), ("follow", "none")]),
        "{}",
        p["driver"]
    );
    let (safe, follow) = (&p["driver"][0], &p["driver"][1]);
    let held_s = follow["plant_time_s"].as_f64().unwrap() - safe["plant_time_s"].as_f64().unwrap();
    assert!(
        (0.9..1.6).contains(&held_s),
        "the driver held its safe state {held_s} s"
    );
    assert_eq!(p["nonzero_pump_outside_run"], 0);
}

#[test]
fn a_backlog_flushed_by_a_stopped_plant_does_not_meet_the_recovery_span() {
    let (p, c) = one_stopped_for_a_second(true);
    let t = transitions(&c);
    assert_eq!(
        &t[..3],
        pair(&[("run", "none"), ("safe", "sensor_timeout"), ("run", "none")]),
        "{t:?}"
    );
    assert!(
        p["late_periods"].as_u64().unwrap() > 10,
        "the plant flushed its missed periods"
    );
    // The frames stopped three periods before the trip and came back, about 1 s after they
    // stopped, as a burst of some 50 periods at once: run again only ten periods after that.
    let (safe, back) = (
        c["transitions"][1]["time_s"].as_f64().unwrap(),
        c["transitions"][2]["time_s"].as_f64().unwrap(),
    );
    let resumed = safe - 3.0 * PERIOD_S + 1.0;
    println!("safe at {safe:.3} s, run again at {back:.3} s");
    assert!(
        back - resumed >= 8.0 * PERIOD_S,
        "run {:.0} ms after the burst",
        (back - resumed) * 1e3
    );
    assert!(
        back - resumed < 0.5,
        "run {:.0} ms after the burst",
        (back - resumed) * 1e3
    );
}

#[test]
fn every_log_line_has_a_time_and_a_flood_of_malformed_datagrams_is_throttled() {
    // The test binds the plant's address and sends the controller 1000 datagrams that are no
    // cannelloni packets within about a second.
    let plant_socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let plant_addr = plant_socket.local_addr().unwrap();
    let controller_port = free_port();
    let bus = format!("udp:127.0.0.1:{controller_port}={plant_addr}");
    let c = spawn(
        CONTROLLER,
        &[
            "--controller",
            "pd",
            "--reference",
            "scenario:step",
            "--bus",
            &bus,
            "--duration",
            "2.5",
        ],
    );
    std::thread::sleep(Duration::from_millis(500));
    for k in 0..1000u32 {
        plant_socket
            .send_to(&[9, 9, k as u8], ("127.0.0.1", controller_port))
            .unwrap();
        if k % 10 == 0 {
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    let out = c.wait_with_output().unwrap();
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    for line in stderr.lines() {
        let mut words = line.split(' ');
        let (t, event) = (words.next().unwrap_or(""), words.next().unwrap_or(""));
        assert!(
            t.strip_prefix("t=").is_some_and(|v| v.parse::<f64>().is_ok()) && event.starts_with("event="),
            "{line}"
        );
    }
    let malformed: Vec<&str> = stderr.lines().filter(|l| l.contains("event=malformed_input")).collect();
    assert!(
        (2..=5).contains(&malformed.len()),
        "{} lines:\n{}",
        malformed.len(),
        malformed.join("\n")
    );
    let suppressed: u64 = malformed
        .iter()
        .filter_map(|l| l.split("suppressed=").nth(1))
        .map(|n| n.trim().parse::<u64>().unwrap())
        .sum();
    // The text summary: snake_case states, the malformed count (loopback may drop a few
    // datagrams if the controller is descheduled).
    assert!(stdout.contains("state=safe reason=shutdown"), "{stdout}");
    let counted: u64 = stdout
        .split("malformed_input=")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!((900..=1000).contains(&counted), "{counted} malformed datagrams counted");
    let written = malformed.iter().filter(|l| l.contains("reason=")).count() as u64;
    assert_eq!(written + suppressed, counted, "every datagram written or counted");
}

#[test]
fn an_slcan_device_that_opens_but_takes_no_data_is_retried_ever_more_slowly() {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    // A pty whose other end never reads, its buffer filled first: every open succeeds, and
    // every connection fails once the controller's queue is full.
    let pty = nix::pty::openpty(None, None).unwrap();
    let mut settings = nix::sys::termios::tcgetattr(&pty.slave).unwrap();
    nix::sys::termios::cfmakeraw(&mut settings);
    nix::sys::termios::tcsetattr(&pty.slave, nix::sys::termios::SetArg::TCSANOW, &settings).unwrap();
    let path = nix::unistd::ttyname(&pty.slave).unwrap();
    let mut filler = std::fs::OpenOptions::new()
        .write(true)
        .custom_flags(nix::fcntl::OFlag::O_NONBLOCK.bits())
        .open(&path)
        .unwrap();
    while filler.write(&[b'\r'; 4096]).is_ok_and(|n| n > 0) {}
    let bus = format!("slcan:{}", path.display());
    let c = spawn(
        CONTROLLER,
        &[
            "--controller",
            "pd",
            "--reference",
            "scenario:step",
            "--bus",
            &bus,
            "--rate-hz",
            "200",
            "--duration",
            "5",
            "--json",
        ],
    );
    let out = c.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let waits: Vec<u64> = stderr
        .lines()
        .filter(|l| l.contains("event=transport_lost"))
        .filter_map(|l| l.split("retry_ms=").nth(1))
        .map(|ms| ms.split(' ').next().unwrap().parse().unwrap())
        .collect();
    assert!(waits.len() >= 4, "{stderr}");
    assert_eq!(&waits[..4], [100, 200, 400, 800], "the wait doubles: {waits:?}");
    let s: Value = serde_json::from_slice(&out.stdout).unwrap();
    let reconnects = s["reconnects"].as_u64().unwrap();
    assert!(
        reconnects + 1 >= waits.len() as u64 && reconnects >= 3,
        "{reconnects} reconnects"
    );
    drop(pty);
}
