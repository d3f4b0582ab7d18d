//! A bus end driven line by line on stdin, for checking a transport against other tools
//! (`tests/python/test_deploy_codec.py` runs it against python-can's `slcan` interface):
//!
//! ```text
//! cargo run --release -p valveless-deploy --example bus_peer -- SPEC [--log FILE]
//!   send 0CFF1080#A900D20400000000   →  sent
//!   recv 500                          →  0CFF1080#A900D20400000000   (or: none)
//!   quit
//! ```
//!
//! `SPEC` is any `--bus` specification (`slcan:/dev/pts/3`, `udp:127.0.0.1:20000=127.0.0.1:20001`,
//! …); `recv N` waits up to N ms. A failed command prints `error: …` and the peer goes on.
//! `--log FILE` writes every frame sent and received to a candump log (interface `can0`).

use std::io::{BufRead, Write};
use std::time::Duration;
use valveless_deploy::bus;
use valveless_deploy::candump::CandumpLog;
use valveless_deploy::frame::{Bus, Frame};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (spec, log) = match args.as_slice() {
        [spec] => (spec, None),
        [spec, flag, path] if flag == "--log" => (spec, Some(path)),
        _ => {
            eprintln!("usage: bus_peer SPEC [--log FILE]  (commands on stdin, see the source)");
            std::process::exit(2);
        }
    };
    let mut bus = bus::open(spec).unwrap_or_else(|error| {
        eprintln!("{error}");
        std::process::exit(1);
    });
    let mut log = log.map(|path| {
        CandumpLog::create(path, "can0").unwrap_or_else(|error| {
            eprintln!("{error}");
            std::process::exit(1);
        })
    });
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for line in std::io::stdin().lock().lines() {
        let line = line.expect("stdin is readable");
        let answer = match line.split_once(' ').unwrap_or((line.as_str(), "")) {
            ("send", frame) => send(bus.as_mut(), frame, log.as_mut()),
            ("recv", ms) => recv(bus.as_mut(), ms, log.as_mut()),
            ("quit", _) => break,
            _ => Err(format!("unknown command `{line}`: send ID#HEX, recv MS or quit")),
        };
        let text = answer.unwrap_or_else(|error| format!("error: {error}"));
        writeln!(out, "{text}").expect("stdout is writable");
        out.flush().expect("stdout is writable");
    }
    if let Some(log) = log.as_mut() {
        log.flush().unwrap_or_else(|error| eprintln!("{error}"));
    }
}

fn send(bus: &mut dyn Bus, text: &str, log: Option<&mut CandumpLog>) -> Result<String, String> {
    let frame = parse(text)?;
    bus.send(&frame).map_err(|e| e.to_string())?;
    if let Some(log) = log {
        log.log(&frame).map_err(|e| e.to_string())?;
    }
    Ok("sent".to_owned())
}

fn recv(bus: &mut dyn Bus, ms: &str, log: Option<&mut CandumpLog>) -> Result<String, String> {
    let ms: u64 = ms.trim().parse().map_err(|_| format!("`{ms}`: milliseconds"))?;
    match bus.recv(Duration::from_millis(ms)).map_err(|e| e.to_string())? {
        None => Ok("none".to_owned()),
        Some(frame) => {
            if let Some(log) = log {
                log.log(&frame).map_err(|e| e.to_string())?;
            }
            let data: String = frame.payload().iter().map(|b| format!("{b:02X}")).collect();
            Ok(format!("{:08X}#{data}", frame.id))
        }
    }
}

fn parse(text: &str) -> Result<Frame, String> {
    let (id, data) = text.trim().split_once('#').ok_or("expected ID#HEX")?;
    let id = u32::from_str_radix(id, 16).map_err(|_| format!("id `{id}`: not hex"))?;
    if data.len() % 2 != 0 || data.len() > 16 {
        return Err(format!("data `{data}`: 0…8 bytes in hex"));
    }
    let mut frame = Frame {
        id,
        len: (data.len() / 2) as u8,
        ..Frame::default()
    };
    for (i, pair) in data.as_bytes().chunks(2).enumerate() {
        let pair = std::str::from_utf8(pair).map_err(|_| "data is not ASCII")?;
        frame.data[i] = u8::from_str_radix(pair, 16).map_err(|_| format!("data `{data}`: not hex"))?;
    }
    Ok(frame)
}
