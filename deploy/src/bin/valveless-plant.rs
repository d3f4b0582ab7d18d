//! `valveless-plant`: the test-bed simulated in real time on the other end of the bus
//! (hardware-in-the-loop, DESIGN §7; `valveless_deploy::plant_loop`).
//!
//! ```text
//! valveless-plant --scenario step --seed 1 --bus udp:127.0.0.1:20000=127.0.0.1:20001 --json
//! valveless-plant --scenario two-sine-82kg --faults drop=0.05,corrupt=0.01,stall-at-s=10 --bus …
//! valveless-plant --scenario step --setpoints --bus …   # with valveless-controller --reference can
//! ```
//!
//! Exit status: 0 after a run (including a run the benchmark would count as failed: see the
//! summary), 1 if no controller came up in run within `--wait-s`, 2 for bad arguments.

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use valveless_deploy::candump::CandumpLog;
use valveless_deploy::config::{DeployConfig, check_seconds, resolve_scenario};
use valveless_deploy::control_loop::RATE_RANGE_HZ;
use valveless_deploy::faults::FaultSpec;
use valveless_deploy::plant_loop::{PlantLoop, PlantSettings, PlantSummary};

/// Simulates the test-bed in real time on a CAN bus.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Cli {
    /// A scenario of the suite (e.g. `two-sine-82kg`), a built-in scenario or a scenario file.
    #[arg(long)]
    scenario: String,
    /// Suite whose scenarios `--scenario` names.
    #[arg(long, default_value = "thesis-v1")]
    suite: String,
    /// Episode seed (the true plant, noise and the injected faults).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// `udp:LOCAL=REMOTE`, `slcan:/dev/pts/N` or `socketcan:can0`.
    #[arg(long)]
    bus: String,
    /// Control and sensor rate [Hz] (default: the scenario's).
    #[arg(long)]
    rate_hz: Option<f64>,
    /// Run length after the start [s], at most an hour (default: the scenario's duration).
    #[arg(long)]
    duration: Option<f64>,
    /// Faults on the sensor frames: drop=P,corrupt=P,delay-ms=D,stall-at-s=T,stall-for-s=S.
    #[arg(long, default_value = "")]
    faults: String,
    /// Longest wait for the controller's heartbeat in run [s], at most a day.
    #[arg(long, default_value_t = 30.0)]
    wait_s: f64,
    /// Also play the supervisor: send the scenario's reference as PositionSetpoint frames (for
    /// `valveless-controller --reference can`).
    #[arg(long)]
    setpoints: bool,
    /// Deployment configuration (its node ids, `[safe_state]` and `[safety]`: the alive-counter
    /// step and the pump-driver watchdog).
    #[arg(long, value_name = "DEPLOY_TOML")]
    config: Option<PathBuf>,
    /// Write every frame sent and received to this candump log.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(summary) => {
            if cli.json {
                println!("{}", serde_json::to_string_pretty(&summary).unwrap_or_default());
            } else {
                println!(
                    "scenario={} seed={} periods={} rms_error_mm={:.3} max_error_mm={:.3} failure={} driver_state={} driver_reason={} driver_safe_periods={}",
                    summary.scenario,
                    summary.seed,
                    summary.periods,
                    summary.rms_error_m * 1e3,
                    summary.metrics.max_error_m * 1e3,
                    summary.failure.as_deref().unwrap_or("none"),
                    summary.driver_state.name(),
                    summary.driver_reason.name(),
                    summary.driver_safe_periods
                );
                let f = &summary.frames;
                println!(
                    "received={} sent={} rejected crc={} counter={} range={} length={} unknown_id={} bus_errors={} held_periods={} heartbeat_changes={}",
                    f.received,
                    f.sent,
                    f.crc_rejected,
                    f.counter_rejected,
                    f.range_rejected,
                    f.length_rejected,
                    f.unknown_id,
                    f.bus_errors,
                    summary.held_periods,
                    summary.heartbeat.len()
                );
            }
            if summary.started {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(message) => {
            eprintln!("valveless-plant: {message}");
            ExitCode::from(2)
        }
    }
}

/// The longest `--duration` [s]: an hour.
const MAX_DURATION_S: f64 = 3600.0;
/// The longest `--wait-s` [s]: a day.
const MAX_WAIT_S: f64 = 86_400.0;

fn run(cli: &Cli) -> Result<PlantSummary, String> {
    let faults = FaultSpec::parse(&cli.faults).map_err(|e| format!("--faults {}: {e}", cli.faults))?;
    let config = match &cli.config {
        Some(path) => DeployConfig::load(path).map_err(|e| e.to_string())?,
        None => DeployConfig::default(),
    };
    let (name, scenario) = resolve_scenario(&cli.scenario, &cli.suite).map_err(|e| format!("--scenario: {e}"))?;
    let mut episode = scenario
        .sample(cli.seed)
        .map_err(|e| format!("--scenario {name}: {e}"))?;
    if let Some(rate) = cli.rate_hz {
        let (low, high) = RATE_RANGE_HZ;
        if !(low..=high).contains(&rate) {
            return Err(format!("--rate-hz {rate}: must be {low}…{high} Hz"));
        }
        episode.control_rate_hz = rate;
    }
    if let Some(d) = cli.duration {
        check_seconds(
            "--duration",
            d,
            MAX_DURATION_S,
            "an hour: the plant keeps every period for the benchmark's metrics",
        )?;
    }
    check_seconds("--wait-s", cli.wait_s, MAX_WAIT_S, "a day")?;
    let settings = PlantSettings {
        scenario: name,
        seed: cli.seed,
        nodes: config.nodes,
        duration_s: cli.duration,
        wait_s: cli.wait_s,
        faults,
        safety: config.safety,
        safe_state: config.safe_state,
        setpoints: cli.setpoints,
    };
    let log = match &cli.log {
        Some(path) => Some(CandumpLog::create(path, "can0").map_err(|e| format!("--log {}: {e}", path.display()))?),
        None => None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).map_err(|e| format!("signal handler: {e}"))?;
    }
    let mut bus = valveless_deploy::bus::open_standalone(&cli.bus).map_err(|e| format!("--bus {}: {e}", cli.bus))?;
    Ok(PlantLoop::new(settings, episode).run(bus.as_mut(), log, &stop))
}
