//! The message codec as a filter over JSON lines, for checking it against other tools
//! (`tests/python/test_deploy_codec.py` checks it against cantools reading `valveless.dbc`):
//!
//! ```text
//! cargo run --release -p valveless-deploy --example codec_roundtrip -- encode
//!   in:  {"PumpCommand": {"pump_current_ma": 1234.0}}
//!   out: {"id": 218042496, "data": "A900D20400000000"}
//! cargo run --release -p valveless-deploy --example codec_roundtrip -- decode
//!   in:  {"id": 218042496, "data": "A900D20400000000"}
//!   out: {"message": {"PumpCommand": {"pump_current_ma": 1234.0}}}
//! ```
//!
//! One output line per input line, in order; a refused message or a rejected frame prints
//! `{"fault": "<FrameFault variant>", "error": "<its message>"}`. One encoder (or decoder) with
//! the default node ids serves the whole input, so alive counters run on across lines.

use serde_json::{Value, json};
use std::io::{BufRead, Write};
use valveless_deploy::frame::Frame;
use valveless_deploy::messages::{Decoder, Encoder, FrameFault, Message, NodeIds};

fn main() {
    let mode = std::env::args().nth(1).unwrap_or_default();
    if mode != "encode" && mode != "decode" {
        eprintln!("usage: codec_roundtrip encode|decode  (JSON lines on stdin, see the source)");
        std::process::exit(2);
    }
    let mut encoder = Encoder::new(NodeIds::default());
    let mut decoder = Decoder::new(NodeIds::default());
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for line in std::io::stdin().lock().lines() {
        let line = line.expect("stdin is readable");
        if line.trim().is_empty() {
            continue;
        }
        let answer = if mode == "encode" {
            encode(&mut encoder, &line)
        } else {
            decode(&mut decoder, &line)
        };
        writeln!(out, "{answer}").expect("stdout is writable");
    }
}

fn encode(encoder: &mut Encoder, line: &str) -> Value {
    let message: Message = match serde_json::from_str(line) {
        Ok(message) => message,
        Err(error) => return json!({ "error": format!("not a message: {error}") }),
    };
    match encoder.encode(&message) {
        Ok(frame) => json!({ "id": frame.id, "data": hex(frame.payload()) }),
        Err(fault) => fault_json(&fault),
    }
}

fn decode(decoder: &mut Decoder, line: &str) -> Value {
    let frame = match parse_frame(line) {
        Ok(frame) => frame,
        Err(error) => return json!({ "error": error }),
    };
    match decoder.decode(&frame) {
        Ok(message) => json!({ "message": message }),
        Err(fault) => fault_json(&fault),
    }
}

fn parse_frame(line: &str) -> Result<Frame, String> {
    let value: Value = serde_json::from_str(line).map_err(|e| format!("not JSON: {e}"))?;
    let id = value["id"].as_u64().ok_or("no integer `id`")?;
    let data = value["data"].as_str().ok_or("no hex string `data`")?;
    if data.len() % 2 != 0 || data.len() > 16 {
        return Err(format!("data `{data}`: 0…8 bytes in hex"));
    }
    let mut frame = Frame {
        id: u32::try_from(id).map_err(|_| "id exceeds 32 bits")?,
        ..Frame::default()
    };
    for (i, pair) in data.as_bytes().chunks(2).enumerate() {
        let pair = std::str::from_utf8(pair).map_err(|_| "data is not ASCII")?;
        frame.data[i] = u8::from_str_radix(pair, 16).map_err(|_| format!("data `{data}`: not hex"))?;
    }
    frame.len = (data.len() / 2) as u8;
    Ok(frame)
}

fn fault_json(fault: &FrameFault) -> Value {
    let debug = format!("{fault:?}");
    let variant = debug.split([' ', '{', '(']).next().unwrap_or_default();
    json!({ "fault": variant, "error": fault.to_string() })
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02X}")).collect()
}
