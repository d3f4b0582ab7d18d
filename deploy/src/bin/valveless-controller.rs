//! `valveless-controller`: a controller of the registry (or the top of a leaderboard) at a
//! fixed rate on a CAN bus, behind the safety state machine (DESIGN §7;
//! `valveless_deploy::control_loop`).
//!
//! ```text
//! valveless-controller --controller pd --reference scenario:step --bus udp:127.0.0.1:20001=127.0.0.1:20000
//! valveless-controller --from-leaderboard out/results.json --reference can --bus slcan:/dev/pts/3 --log bus.log
//! ```
//!
//! Exit status: 0 after a stop (SIGINT, SIGTERM or `--duration`), 2 for bad arguments or a bus
//! that cannot be opened at start.

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;
use valveless_deploy::candump::CandumpLog;
use valveless_deploy::config::{DeployConfig, check_seconds, resolve_scenario, top_of_leaderboard};
use valveless_deploy::control_loop::{ControlLoop, ControllerSummary, LoopSettings, RATE_RANGE_HZ, ReferenceSource};
use valveless_deploy::event_log::EventLog;
use valveless_env::reference::ReferenceTrajectory;

/// Runs a controller at a fixed rate against a CAN bus.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Cli {
    /// Controller spec of the registry (`pd`, `adaptive+vl`, `policy:<dir>`, …).
    #[arg(
        long,
        conflicts_with = "from_leaderboard",
        required_unless_present = "from_leaderboard"
    )]
    controller: Option<String>,
    /// Deploy the top-ranked controller of a results file (`valveless bench --json`).
    #[arg(long, value_name = "RESULTS_JSON")]
    from_leaderboard: Option<PathBuf>,
    /// Control rate [Hz], 1…200.
    #[arg(long, default_value_t = 50.0)]
    rate_hz: f64,
    /// Deployment configuration (node ids, prior, safe state, safety thresholds, reconnection).
    #[arg(long, value_name = "DEPLOY_TOML")]
    config: Option<PathBuf>,
    /// `scenario:<suite scenario | built-in | file>` (its reference trajectory) or `can`
    /// (Setpoint frames from a supervisor).
    #[arg(long)]
    reference: String,
    /// Suite whose scenarios `--reference scenario:NAME` names.
    #[arg(long, default_value = "thesis-v1")]
    suite: String,
    /// Episode seed whose reference is drawn (for scenarios with a random reference).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// `udp:LOCAL=REMOTE`, `slcan:/dev/pts/N` or `socketcan:can0`.
    #[arg(long)]
    bus: String,
    /// Stop after this many seconds, at most a year (default: at SIGINT/SIGTERM).
    #[arg(long)]
    duration: Option<f64>,
    /// Write every frame sent and received to this candump log.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(summary) => {
            print_summary(&summary);
            ExitCode::SUCCESS
        }
        Err(message) => {
            eprintln!("valveless-controller: {message}");
            ExitCode::from(2)
        }
    }
}

/// The longest `--duration` [s]: a year.
const MAX_DURATION_S: f64 = 365.0 * 86_400.0;

fn run(cli: Cli) -> Result<(Cli, ControllerSummary), String> {
    let started = Instant::now();
    let (low, high) = RATE_RANGE_HZ;
    if !(low..=high).contains(&cli.rate_hz) {
        return Err(format!("--rate-hz {}: must be {low}…{high} Hz", cli.rate_hz));
    }
    if let Some(d) = cli.duration {
        check_seconds(
            "--duration",
            d,
            MAX_DURATION_S,
            "a year; leave --duration out to run until SIGINT/SIGTERM",
        )?;
    }
    let config = match &cli.config {
        Some(path) => DeployConfig::load(path).map_err(|e| e.to_string())?,
        None => DeployConfig::default(),
    };
    let (spec, controller_config) = match (&cli.controller, &cli.from_leaderboard) {
        (Some(spec), _) => (spec.clone(), serde_json::Value::Null),
        (None, Some(path)) => {
            let pick = top_of_leaderboard(path).map_err(|e| e.to_string())?;
            let file = path.display().to_string();
            EventLog::new(started).event(
                "leaderboard",
                &[
                    ("file", &file),
                    ("controller", &pick.controller),
                    ("score", &format!("{:.1}", pick.score)),
                ],
            );
            (pick.controller, pick.config)
        }
        (None, None) => return Err("give --controller or --from-leaderboard".into()),
    };
    let period_s = 1.0 / cli.rate_hz;
    let (reference, scenario) = match cli.reference.as_str() {
        "can" => (ReferenceSource::Can, None),
        other => {
            let Some(name) = other.strip_prefix("scenario:") else {
                return Err(format!("--reference {other}: expected scenario:<name|file> or can"));
            };
            let (_, scenario) = resolve_scenario(name, &cli.suite).map_err(|e| format!("--reference {other}: {e}"))?;
            let episode = scenario
                .sample(cli.seed)
                .map_err(|e| format!("--reference {other}: {e}"))?;
            let periods = (episode.duration_s / period_s).round() as usize;
            let samples = ReferenceTrajectory::generate(&episode.reference, period_s, periods)
                .samples()
                .to_vec();
            (ReferenceSource::Trajectory(samples), Some(scenario))
        }
    };
    let prior = config.prior(scenario.as_ref()).map_err(|e| e.to_string())?;
    let controller = valveless_controllers::make(&spec, &prior, &controller_config).map_err(|e| e.to_string())?;
    let settings = LoopSettings {
        rate_hz: cli.rate_hz,
        nodes: config.nodes,
        safe_state: config.safe_state,
        safety: config.safety,
        reconnect: config.reconnect,
        max_current_ma: prior.pump.max_current_ma,
        duration_s: cli.duration,
    };
    let log = match &cli.log {
        Some(path) => Some(CandumpLog::create(path, "can0").map_err(|e| format!("--log {}: {e}", path.display()))?),
        None => None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).map_err(|e| format!("signal handler: {e}"))?;
    }
    let bus_spec = cli.bus.clone();
    let mut open = || valveless_deploy::bus::open_standalone(&bus_spec);
    let summary = ControlLoop::new(settings, controller, reference)
        .run(&mut open, log, &stop)
        .map_err(|e| format!("--bus {}: {e}", cli.bus))?;
    Ok((cli, summary))
}

fn print_summary((cli, s): &(Cli, ControllerSummary)) {
    if cli.json {
        println!("{}", serde_json::to_string_pretty(s).unwrap_or_default());
        return;
    }
    println!(
        "controller={} bus={} rate_hz={} ticks={} run_ticks={} state={} reason={} stalls={}",
        s.controller, s.bus, s.rate_hz, s.ticks, s.run_ticks, s.state, s.reason, s.stalls
    );
    println!(
        "deadline_misses={} compute_us p50={:.1} p99={:.1} p99.9={:.1} max={:.1} send_latency_us p50={:.1} p99={:.1} p99.9={:.1} max={:.1}",
        s.deadline_misses,
        s.compute_us.p50,
        s.compute_us.p99,
        s.compute_us.p999,
        s.compute_us.max,
        s.send_latency_us.p50,
        s.send_latency_us.p99,
        s.send_latency_us.p999,
        s.send_latency_us.max
    );
    let f = &s.faults;
    println!(
        "frames_received={} frames_sent={} crc={} counter={} range={} length={} timeouts={} foreign_frames={} foreign_rejected={} unknown_id={} malformed_input={} reconnects={}",
        s.frames_received,
        s.frames_sent,
        f.crc,
        f.counter,
        f.range,
        f.length,
        f.timeouts,
        s.foreign_frames,
        s.foreign_rejected,
        s.unknown_id,
        s.malformed_input,
        s.reconnects
    );
}
