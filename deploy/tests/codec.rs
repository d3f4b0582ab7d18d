//! The frames of `deploy/valveless.dbc`: the DBC file and the Rust tables agree, every signal
//! round-trips within its resolution, the CRC matches an independent implementation, and every
//! [`FrameFault`] is raised where it should be.

use valveless_deploy::frame::Frame;
use valveless_deploy::messages::{
    ControllerState, DBC, Decoder, Encoder, FrameFault, MESSAGES, Message, MessageKind, MessageSpec, Node, NodeIds,
    SafeReason, SignalSpec, Status, crc8_sae_j1850, e2e_crc,
};

// ---------------------------------------------------------------------------------------------
// The DBC file and the tables

/// One `SG_` line: name, start bit, length, signed, factor, offset, minimum, maximum, unit.
#[derive(Debug, PartialEq)]
struct DbcSignal {
    name: String,
    start_bit: u8,
    length: u8,
    signed: bool,
    factor: f64,
    offset: f64,
    minimum: f64,
    maximum: f64,
    unit: String,
}

/// One `BO_` line with its `SG_` lines.
#[derive(Debug)]
struct DbcMessage {
    raw_id: u32,
    name: String,
    length: u8,
    sender: String,
    signals: Vec<DbcSignal>,
}

/// The `BO_`/`SG_` lines of a DBC text (the subset this file uses: Intel byte order).
fn parse_dbc(text: &str) -> Vec<DbcMessage> {
    let mut messages: Vec<DbcMessage> = Vec::new();
    for line in text.lines() {
        let line = line.trim();
        if let Some(rest) = line.strip_prefix("BO_ ") {
            // BO_ 2365526144 PumpCommand: 8 Controller
            let fields: Vec<&str> = rest.split_whitespace().collect();
            assert_eq!(fields.len(), 4, "{line}");
            messages.push(DbcMessage {
                raw_id: fields[0].parse().unwrap(),
                name: fields[1].trim_end_matches(':').to_owned(),
                length: fields[2].parse().unwrap(),
                sender: fields[3].to_owned(),
                signals: Vec::new(),
            });
        } else if let Some(rest) = line.strip_prefix("SG_ ") {
            // SG_ name : 16|16@1- (1,0) [-3000|3000] "mA" Plant
            let (name, rest) = rest.split_once(" : ").unwrap();
            let (layout, rest) = rest.split_once(' ').unwrap();
            let (bits, order_sign) = layout.split_once('@').unwrap();
            let (start, length) = bits.split_once('|').unwrap();
            assert!(order_sign.starts_with('1'), "{name}: not little-endian (Intel)");
            let (scaling, rest) = rest.split_once(' ').unwrap();
            let (factor, offset) = scaling.trim_matches(['(', ')']).split_once(',').unwrap();
            let (limits, rest) = rest.split_once(' ').unwrap();
            let (minimum, maximum) = limits.trim_matches(['[', ']']).split_once('|').unwrap();
            let unit = rest.split('"').nth(1).unwrap();
            messages.last_mut().expect("SG_ after a BO_").signals.push(DbcSignal {
                name: name.to_owned(),
                start_bit: start.parse().unwrap(),
                length: length.parse().unwrap(),
                signed: order_sign.ends_with('-'),
                factor: factor.parse().unwrap(),
                offset: offset.parse().unwrap(),
                minimum: minimum.parse().unwrap(),
                maximum: maximum.parse().unwrap(),
                unit: unit.to_owned(),
            });
        }
    }
    messages
}

fn dbc_signal(spec: &SignalSpec) -> DbcSignal {
    DbcSignal {
        name: spec.name.to_owned(),
        start_bit: spec.start_bit,
        length: spec.length,
        signed: spec.signed,
        factor: spec.factor,
        offset: spec.offset,
        minimum: spec.minimum,
        maximum: spec.maximum,
        unit: spec.unit.to_owned(),
    }
}

fn header_signal(name: &str, (start_bit, length): (u8, u8)) -> DbcSignal {
    let maximum = f64::from((1u16 << length) - 1);
    let unit = String::new();
    DbcSignal {
        name: name.to_owned(),
        start_bit,
        length,
        signed: false,
        factor: 1.0,
        offset: 0.0,
        minimum: 0.0,
        maximum,
        unit,
    }
}

fn node_name(node: Node) -> &'static str {
    match node {
        Node::Controller => "Controller",
        Node::Plant => "Plant",
        Node::Supervisor => "Supervisor",
    }
}

#[test]
fn the_dbc_file_has_every_message_and_signal_of_the_rust_tables_and_nothing_else() {
    let dbc = parse_dbc(DBC);
    assert_eq!(dbc.len(), MESSAGES.len());
    for (spec, message) in MESSAGES.iter().zip(&dbc) {
        assert_eq!(message.name, spec.name);
        // Extended identifiers carry bit 31 in a DBC.
        assert_eq!(
            message.raw_id,
            spec.id(&NodeIds::default()) | 0x8000_0000,
            "{}",
            spec.name
        );
        assert_eq!(message.length, MessageSpec::LEN, "{}", spec.name);
        assert_eq!(message.sender, node_name(spec.sender), "{}", spec.name);
        let mut expected = vec![
            header_signal("crc", MessageSpec::CRC_BITS),
            header_signal("alive_counter", MessageSpec::COUNTER_BITS),
        ];
        expected.extend(spec.signals.iter().map(dbc_signal));
        assert_eq!(message.signals, expected, "{}", spec.name);
    }
    for (kind, spec) in MessageKind::ALL.iter().zip(&MESSAGES) {
        assert_eq!(kind.spec().kind, *kind);
        assert_eq!(kind.name(), spec.name);
    }
}

#[test]
fn the_dbc_file_names_the_states_and_reasons_comments_every_signal_and_gives_the_node_ids() {
    let status = MessageKind::ControllerStatus.spec().id(&NodeIds::default()) | 0x8000_0000;
    let states: String = ControllerState::ALL
        .iter()
        .enumerate()
        .map(|(raw, state)| format!(" {raw} \"{state}\""))
        .collect();
    assert!(DBC.contains(&format!("VAL_ {status} state{states} ;")));
    let reasons: String = SafeReason::ALL
        .iter()
        .enumerate()
        .map(|(raw, r)| format!(" {raw} \"{r}\""))
        .collect();
    assert!(DBC.contains(&format!("VAL_ {status} safe_reason{reasons} ;")));
    for spec in &MESSAGES {
        let raw_id = spec.id(&NodeIds::default()) | 0x8000_0000;
        assert!(DBC.contains(&format!("CM_ BO_ {raw_id} \"")), "{}", spec.name);
        assert!(
            DBC.contains(&format!("data ID 0x{:04X}", spec.data_id())),
            "{}",
            spec.name
        );
        for name in ["crc", "alive_counter"]
            .into_iter()
            .chain(spec.signals.iter().map(|s| s.name))
        {
            assert!(
                DBC.contains(&format!("CM_ SG_ {raw_id} {name} \"")),
                "{}.{name}",
                spec.name
            );
        }
        assert!(
            DBC.contains(&format!("BA_ \"VFrameFormat\" BO_ {raw_id} 3;")),
            "{}",
            spec.name
        );
    }
    let nodes = NodeIds::default();
    for node in [Node::Controller, Node::Plant, Node::Supervisor] {
        let line = format!(
            "BA_ \"NmStationAddress\" BU_ {} {};",
            node_name(node),
            nodes.address(node)
        );
        assert!(DBC.contains(&line), "{line}");
    }
}

#[test]
fn the_identifier_table_of_the_module_docs_matches_the_tables() {
    let docs = include_str!("../src/messages/mod.rs");
    for spec in &MESSAGES {
        let row = format!("//! | `{}` | `{:08X}` |", spec.name, spec.id(&NodeIds::default()));
        assert!(docs.contains(&row), "{row}");
    }
}

#[test]
fn identifiers_are_j1939_priority_proprietary_b_pgn_and_the_senders_address() {
    let nodes = NodeIds {
        controller: 0x11,
        plant: 0x22,
        supervisor: 0x33,
    };
    for spec in &MESSAGES {
        let id = spec.id(&nodes);
        assert!(id <= Frame::MAX_ID);
        assert_eq!(id >> 26, u32::from(spec.priority));
        assert_eq!((id >> 16) & 0xFF, 0xFF, "{}: PDU2 proprietary B", spec.name); // PF
        assert_eq!((id >> 8) & 0xFFFF, u32::from(spec.pgn));
        assert_eq!(id & 0xFF, u32::from(nodes.address(spec.sender)));
        assert_eq!(spec.data_id(), spec.pgn);
    }
    let pgns: std::collections::HashSet<u16> = MESSAGES.iter().map(|m| m.pgn).collect();
    assert_eq!(pgns.len(), MESSAGES.len(), "one PGN (and data ID) per message");
}

#[test]
fn node_ids_read_from_toml_with_defaults_for_the_missing_ones() {
    let nodes: NodeIds = toml::from_str("controller = 0x10\nplant = 32").unwrap();
    assert_eq!(
        nodes,
        NodeIds {
            controller: 0x10,
            plant: 0x20,
            supervisor: 0x82
        }
    );
    assert!(toml::from_str::<NodeIds>("controler = 1").is_err());
    let mut encoder = Encoder::new(nodes);
    let frame = encoder.encode(&Message::PumpCommand { pump_current_ma: 0.0 }).unwrap();
    assert_eq!(frame.id, 0x0CFF_1010);
    assert_eq!(
        Decoder::new(NodeIds::default()).decode(&frame),
        Err(FrameFault::UnknownId { id: frame.id })
    );
    assert!(Decoder::new(nodes).decode(&frame).is_ok());
}

// ---------------------------------------------------------------------------------------------
// CRC

#[test]
fn crc8_sae_j1850_matches_the_catalogue_check_and_the_autosar_test_vectors() {
    // Check value of CRC-8/SAE-J1850 and the vectors of AUTOSAR's CRC library specification
    // (SWS_Crc, CRC8 SAE J1850), confirmed with python's crccheck.crc.Crc8SaeJ1850.
    let vectors: [(&[u8], u8); 8] = [
        (b"123456789", 0x4B),
        (&[0x00, 0x00, 0x00, 0x00], 0x59),
        (&[0xF2, 0x01, 0x83], 0x37),
        (&[0x0F, 0xAA, 0x00, 0x55], 0x79),
        (&[0x00, 0xFF, 0x55, 0x11], 0xB8),
        (&[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF], 0xCB),
        (&[0x92, 0x6B, 0x55], 0x8C),
        (&[0xFF, 0xFF, 0xFF, 0xFF], 0x74),
    ];
    for (bytes, crc) in vectors {
        assert_eq!(crc8_sae_j1850(bytes), crc, "{bytes:02X?}");
    }
}

#[test]
fn the_frame_crc_covers_the_data_id_low_byte_first_then_bytes_1_to_7() {
    // crccheck: Crc8SaeJ1850.calc(bytes([0x10, 0xFF, 0x05, 0xD2, 0x04, 0, 0, 0, 0])) == 0x9D
    let data = [0x00, 0x05, 0xD2, 0x04, 0, 0, 0, 0];
    assert_eq!(e2e_crc(0xFF10, &data), 0x9D);
    assert_eq!(
        e2e_crc(0xFF10, &data),
        crc8_sae_j1850(&[0x10, 0xFF, 0x05, 0xD2, 0x04, 0, 0, 0, 0])
    );
    assert_ne!(e2e_crc(0xFF11, &data), 0x9D, "another data ID, another CRC");
    // Byte 0 is not covered.
    assert_eq!(e2e_crc(0xFF10, &[0xEE, 0x05, 0xD2, 0x04, 0, 0, 0, 0]), 0x9D);

    let mut encoder = Encoder::new(NodeIds::default());
    for _ in 0..5 {
        encoder.encode(&Message::PumpCommand { pump_current_ma: 0.0 }).unwrap();
    }
    let frame = encoder
        .encode(&Message::PumpCommand {
            pump_current_ma: 1234.0,
        })
        .unwrap();
    assert_eq!(
        frame,
        Frame {
            id: 0x0CFF_1080,
            len: 8,
            data: [0x9D, 0x05, 0xD2, 0x04, 0, 0, 0, 0]
        }
    );
}

// ---------------------------------------------------------------------------------------------
// Round trips

/// Values of a signal to try: its limits, its range in 200 steps, and values between steps.
fn samples(signal: &SignalSpec) -> Vec<f64> {
    let mut values = vec![signal.minimum, signal.maximum];
    let span = signal.maximum - signal.minimum;
    for i in 0..=200 {
        let x = signal.minimum + span * f64::from(i) / 200.0;
        values.push(x);
        // Off the grid by an odd fraction of a step, kept inside the limits.
        values.push((x + 0.37 * signal.factor).min(signal.maximum));
        values.push((x - 0.61 * signal.factor).max(signal.minimum));
    }
    values
}

fn message(kind: MessageKind, values: &[f64]) -> Message {
    match kind {
        MessageKind::PumpCommand => Message::PumpCommand {
            pump_current_ma: values[0],
        },
        MessageKind::ValveCommand => Message::ValveCommand {
            valve_a: values[0],
            valve_b: values[1],
        },
        MessageKind::CylinderPosition => Message::Position { position_m: values[0] },
        MessageKind::LinePressures => Message::Pressures {
            pressure_a_pa: values[0],
            pressure_b_pa: values[1],
        },
        MessageKind::ShaftSpeed => Message::ShaftSpeed {
            shaft_speed_rpm: values[0],
        },
        MessageKind::PositionSetpoint => Message::Setpoint {
            position_m: values[0],
            velocity_m_per_s: values[1],
        },
        MessageKind::ControllerStatus => {
            let count = |x: f64| x.round() as u16;
            Message::Status(Status {
                state: ControllerState::ALL[count(values[0]) as usize],
                reason: SafeReason::ALL[count(values[1]) as usize],
                crc_faults: count(values[2]),
                counter_faults: count(values[3]),
                range_faults: count(values[4]),
                timeouts: count(values[5]),
                deadline_misses: count(values[6]),
                compute_us: count(values[7]),
            })
        }
    }
}

fn values(message: &Message) -> Vec<f64> {
    match *message {
        Message::PumpCommand { pump_current_ma } => vec![pump_current_ma],
        Message::ValveCommand { valve_a, valve_b } => vec![valve_a, valve_b],
        Message::Position { position_m } => vec![position_m],
        Message::Pressures {
            pressure_a_pa,
            pressure_b_pa,
        } => vec![pressure_a_pa, pressure_b_pa],
        Message::ShaftSpeed { shaft_speed_rpm } => vec![shaft_speed_rpm],
        Message::Setpoint {
            position_m,
            velocity_m_per_s,
        } => vec![position_m, velocity_m_per_s],
        Message::Status(s) => [
            s.state as u16,
            s.reason as u16,
            s.crc_faults,
            s.counter_faults,
            s.range_faults,
            s.timeouts,
            s.deadline_misses,
            s.compute_us,
        ]
        .map(f64::from)
        .to_vec(),
    }
}

#[test]
fn every_signal_round_trips_within_half_its_resolution_from_limit_to_limit() {
    let mut encoder = Encoder::new(NodeIds::default());
    let mut decoder = Decoder::new(NodeIds::default());
    let mut frames = 0;
    for spec in &MESSAGES {
        for (index, signal) in spec.signals.iter().enumerate() {
            for value in samples(signal) {
                // The other signals sit mid-range so each frame tests one signal's bits.
                let mut given: Vec<f64> = spec
                    .signals
                    .iter()
                    .map(|s| s.physical((s.raw_limits().0 + s.raw_limits().1) / 2))
                    .collect();
                given[index] = value;
                let sent = message(spec.kind, &given);
                let frame = encoder.encode(&sent).unwrap_or_else(|e| panic!("{}: {e}", signal.path));
                let got = decoder
                    .decode(&frame)
                    .unwrap_or_else(|e| panic!("{}: {e}", signal.path));
                let sent_values = values(&sent);
                for ((s, a), b) in spec.signals.iter().zip(&sent_values).zip(values(&got)) {
                    assert!(
                        (a - b).abs() <= s.factor * (0.5 + 1e-9),
                        "{}: sent {a}, received {b} (resolution {})",
                        s.path,
                        s.factor
                    );
                }
                frames += 1;
            }
        }
    }
    assert!(frames > 10_000);
}

#[test]
fn encoding_rounds_to_the_nearest_step() {
    let mut encoder = Encoder::new(NodeIds::default());
    let mut decoder = Decoder::new(NodeIds::default());
    let mut round_trip = |message: Message| decoder.decode(&encoder.encode(&message).unwrap()).unwrap();
    assert_eq!(
        round_trip(Message::PumpCommand {
            pump_current_ma: -1234.6
        }),
        Message::PumpCommand {
            pump_current_ma: -1235.0
        }
    );
    let Message::Position { position_m } = round_trip(Message::Position {
        position_m: 0.123_456_4,
    }) else {
        panic!()
    };
    assert!((position_m - 0.123_456).abs() < 1e-12);
    let Message::Pressures {
        pressure_a_pa,
        pressure_b_pa,
    } = round_trip(Message::Pressures {
        pressure_a_pa: -100_004.0,
        pressure_b_pa: 20_000_006.0,
    })
    else {
        panic!()
    };
    assert_eq!((pressure_a_pa, pressure_b_pa), (-100_000.0, 20_000_010.0));
}

#[test]
fn the_heartbeat_counts_saturate_at_their_maximum_on_the_bus() {
    let mut encoder = Encoder::new(NodeIds::default());
    let mut decoder = Decoder::new(NodeIds::default());
    let status = Status {
        state: ControllerState::Safe,
        reason: SafeReason::NonFiniteCommand,
        crc_faults: 1000,
        counter_faults: 127,
        range_faults: 128,
        timeouts: u16::MAX,
        deadline_misses: 3,
        compute_us: 5000,
    };
    let got = decoder
        .decode(&encoder.encode(&Message::Status(status)).unwrap())
        .unwrap();
    let expected = Status {
        crc_faults: 127,
        range_faults: 127,
        timeouts: 127,
        compute_us: 4095,
        ..status
    };
    assert_eq!(got, Message::Status(expected));
}

#[test]
fn the_alive_counter_counts_each_message_separately_and_wraps_from_15_to_0() {
    let mut encoder = Encoder::new(NodeIds::default());
    let mut decoder = Decoder::new(NodeIds::default());
    let pump = Message::PumpCommand { pump_current_ma: 1.0 };
    let valves = Message::ValveCommand {
        valve_a: 0.5,
        valve_b: 0.5,
    };
    let mut counters = Vec::new();
    for i in 0..40 {
        let frame = encoder.encode(&pump).unwrap();
        counters.push(frame.data[1] & 0x0F);
        assert!(decoder.decode(&frame).is_ok(), "frame {i}");
        if i % 3 == 0 {
            let frame = encoder.encode(&valves).unwrap();
            assert_eq!(frame.data[1] & 0x0F, (i / 3) as u8 % 16);
            assert!(decoder.decode(&frame).is_ok());
        }
    }
    let expected: Vec<u8> = (0..40).map(|i| i % 16).collect();
    assert_eq!(counters, expected);
    assert_eq!(&counters[14..18], [14, 15, 0, 1]);
}

// ---------------------------------------------------------------------------------------------
// Faults

fn pump_frame(encoder: &mut Encoder, pump_current_ma: f64) -> Frame {
    encoder.encode(&Message::PumpCommand { pump_current_ma }).unwrap()
}

/// `frame` with bytes 1… replaced by `payload` and a CRC that matches.
fn with_payload(frame: Frame, data_id: u16, payload: [u8; 7]) -> Frame {
    let mut data = [0u8; 8];
    data[1..].copy_from_slice(&payload);
    data[0] = e2e_crc(data_id, &data);
    Frame { data, ..frame }
}

#[test]
fn an_unknown_identifier_or_a_wrong_length_is_rejected() {
    let mut encoder = Encoder::new(NodeIds::default());
    let mut decoder = Decoder::new(NodeIds::default());
    let frame = pump_frame(&mut encoder, 10.0);
    for id in [0x0CFF_1081, 0x0CFF_1F80, 0x18FE_F100, 0x123] {
        assert_eq!(
            decoder.decode(&Frame { id, ..frame }),
            Err(FrameFault::UnknownId { id })
        );
    }
    for len in [0, 7] {
        assert_eq!(
            decoder.decode(&Frame { len, ..frame }),
            Err(FrameFault::Length {
                message: "PumpCommand",
                id: frame.id,
                len
            })
        );
    }
    assert!(decoder.decode(&frame).is_ok());
}

#[test]
fn any_flipped_bit_is_a_crc_fault() {
    let mut encoder = Encoder::new(NodeIds::default());
    let frame = encoder
        .encode(&Message::Pressures {
            pressure_a_pa: 1e6,
            pressure_b_pa: 2e6,
        })
        .unwrap();
    for bit in 0..64 {
        let mut corrupted = frame;
        corrupted.data[bit / 8] ^= 1 << (bit % 8);
        let mut decoder = Decoder::new(NodeIds::default());
        assert_eq!(
            decoder.decode(&corrupted),
            Err(FrameFault::Crc {
                message: "LinePressures"
            }),
            "bit {bit}"
        );
    }
    // The CRC covers the data ID: the same payload under another message's identifier fails.
    let position_id = MessageKind::CylinderPosition.spec().id(&NodeIds::default());
    let mut decoder = Decoder::new(NodeIds::default());
    assert_eq!(
        decoder.decode(&Frame {
            id: position_id,
            ..frame
        }),
        Err(FrameFault::Crc {
            message: "CylinderPosition"
        })
    );
}

#[test]
fn a_repeated_or_skipped_counter_is_rejected_and_the_next_frame_in_sequence_accepted() {
    let mut encoder = Encoder::new(NodeIds::default());
    let mut decoder = Decoder::new(NodeIds::default());
    let first = pump_frame(&mut encoder, 1.0); // counter 0
    assert!(decoder.decode(&first).is_ok());
    assert_eq!(
        decoder.decode(&first),
        Err(FrameFault::RepeatedCounter {
            message: "PumpCommand",
            counter: 0
        })
    );
    let _lost = pump_frame(&mut encoder, 2.0); // counter 1
    let third = pump_frame(&mut encoder, 3.0); // counter 2
    assert_eq!(
        decoder.decode(&third),
        Err(FrameFault::SkippedCounter {
            message: "PumpCommand",
            expected: 1,
            got: 2
        })
    );
    // The jump resynchronized the decoder: the stream goes on.
    let fourth = pump_frame(&mut encoder, 4.0);
    assert_eq!(
        decoder.decode(&fourth),
        Ok(Message::PumpCommand { pump_current_ma: 4.0 })
    );
    // A frame whose CRC failed does not count as the last one: the same frame intact passes.
    let mut corrupted = pump_frame(&mut encoder, 5.0);
    let fifth = corrupted;
    corrupted.data[3] ^= 0x40;
    assert!(matches!(decoder.decode(&corrupted), Err(FrameFault::Crc { .. })));
    assert!(decoder.decode(&fifth).is_ok());
}

#[test]
fn after_a_crc_or_length_reject_the_next_frame_may_step_one_further_without_a_fault() {
    // The rejected frame took its step: a corrupted frame costs one rejection, not two, and
    // is not counted lost.
    let mut encoder = Encoder::new(NodeIds::default());
    let mut decoder = Decoder::new(NodeIds::default());
    let frames: Vec<Frame> = (0..12).map(|i| pump_frame(&mut encoder, f64::from(i))).collect();
    assert!(decoder.decode(&frames[0]).is_ok());
    let mut corrupted = frames[1];
    corrupted.data[4] ^= 0x08;
    assert!(matches!(decoder.decode(&corrupted), Err(FrameFault::Crc { .. })));
    assert!(decoder.decode(&frames[2]).is_ok(), "a step of 2 after one CRC reject");
    // Two in a row (one bad CRC, one cut short): a step of 3.
    assert!(matches!(decoder.decode(&corrupted), Err(FrameFault::Crc { .. })));
    assert!(matches!(
        decoder.decode(&Frame { len: 5, ..frames[4] }),
        Err(FrameFault::Length { .. })
    ));
    assert!(decoder.decode(&frames[5]).is_ok(), "a step of 3 after two");
    assert_eq!(decoder.frames_lost(), 0);
    // The allowance is used up by the accepted frame: a later lost frame is a fault again.
    assert!(matches!(
        decoder.decode(&frames[7]),
        Err(FrameFault::SkippedCounter { .. })
    ));
    // A reject allows one step more, not a repeat nor a step back.
    assert!(matches!(decoder.decode(&corrupted), Err(FrameFault::Crc { .. })));
    assert!(matches!(
        decoder.decode(&frames[7]),
        Err(FrameFault::RepeatedCounter { .. })
    ));
    assert!(matches!(decoder.decode(&corrupted), Err(FrameFault::Crc { .. })));
    assert!(matches!(
        decoder.decode(&frames[6]),
        Err(FrameFault::SkippedCounter { .. })
    ));
    // With a tolerance of 2, one reject and one loss before a frame: a step of 3, one lost.
    let mut tolerant = Decoder::new(NodeIds::default()).with_max_counter_delta(2);
    assert!(tolerant.decode(&frames[0]).is_ok());
    assert!(tolerant.decode(&corrupted).is_err());
    assert!(tolerant.decode(&frames[3]).is_ok());
    assert_eq!(tolerant.frames_lost(), 1);
}

#[test]
fn a_max_counter_delta_accepts_that_many_steps_counts_the_lost_frames_and_never_a_step_back() {
    let mut encoder = Encoder::new(NodeIds::default());
    let mut decoder = Decoder::new(NodeIds::default()).with_max_counter_delta(3);
    let frames: Vec<Frame> = (0..20).map(|i| pump_frame(&mut encoder, f64::from(i))).collect();
    assert!(decoder.decode(&frames[0]).is_ok());
    // Steps of 1, 2 and 3 pass (0 and 1 frames lost, then 2)...
    for k in [1, 3, 6] {
        assert!(decoder.decode(&frames[k]).is_ok(), "counter {k}");
    }
    assert_eq!(decoder.frames_lost(), 3);
    // ... a step of 4 does not, nor a step back (a delta of 15), nor a repeat.
    assert_eq!(
        decoder.decode(&frames[10]),
        Err(FrameFault::SkippedCounter {
            message: "PumpCommand",
            expected: 7,
            got: 10
        })
    );
    assert!(matches!(
        decoder.decode(&frames[9]),
        Err(FrameFault::SkippedCounter { .. })
    ));
    assert!(matches!(
        decoder.decode(&frames[9]),
        Err(FrameFault::RepeatedCounter { .. })
    ));
    assert_eq!(decoder.frames_lost(), 3, "rejected frames count no loss");
    // Across the wrap from 15 to 0: counter 9 → 16 (= 0) is a step of 7, too far; 16 → 18 passes.
    assert!(decoder.decode(&frames[16]).is_err());
    assert!(decoder.decode(&frames[18]).is_ok());
    assert_eq!(decoder.frames_lost(), 4);
    // The tolerance is clamped to 1…14.
    let mut strict = Decoder::new(NodeIds::default()).with_max_counter_delta(0);
    assert!(strict.decode(&frames[0]).is_ok());
    assert!(strict.decode(&frames[2]).is_err());
    let mut widest = Decoder::new(NodeIds::default()).with_max_counter_delta(200);
    assert!(widest.decode(&frames[15]).is_ok());
    assert!(widest.decode(&frames[14]).is_err(), "15 steps ahead is one step back");
}

#[test]
fn the_first_frame_after_new_or_reset_is_accepted_whatever_its_counter() {
    let mut encoder = Encoder::new(NodeIds::default());
    for _ in 0..9 {
        pump_frame(&mut encoder, 0.0);
    }
    let frame = pump_frame(&mut encoder, 0.0);
    assert_eq!(frame.data[1] & 0x0F, 9);
    let mut decoder = Decoder::new(NodeIds::default());
    assert!(decoder.decode(&frame).is_ok());
    assert!(matches!(
        decoder.decode(&frame),
        Err(FrameFault::RepeatedCounter { .. })
    ));
    decoder.reset();
    assert!(decoder.decode(&frame).is_ok());
}

#[test]
fn a_raw_value_outside_the_limits_is_out_of_range_on_decode() {
    let nodes = NodeIds::default();
    let mut decoder = Decoder::new(nodes);
    let pump = Frame {
        id: MessageKind::PumpCommand.spec().id(&nodes),
        len: 8,
        data: [0; 8],
    };
    // 3001 mA = 0x0BB9; counter 0
    let frame = with_payload(pump, 0xFF10, [0x00, 0xB9, 0x0B, 0, 0, 0, 0]);
    assert_eq!(
        decoder.decode(&frame),
        Err(FrameFault::OutOfRange {
            signal: "PumpCommand.pump_current_ma",
            value: 3001.0
        })
    );
    // −3001 mA = 0xF447; counter 1 (the rejected frame's counter still counted)
    let frame = with_payload(pump, 0xFF10, [0x01, 0x47, 0xF4, 0, 0, 0, 0]);
    assert_eq!(
        decoder.decode(&frame),
        Err(FrameFault::OutOfRange {
            signal: "PumpCommand.pump_current_ma",
            value: -3001.0
        })
    );
    let status = Frame {
        id: MessageKind::ControllerStatus.spec().id(&nodes),
        ..pump
    };
    // state = 3 (bits 12–13) and safe_reason = 7 (bits 14–16)
    let frame = with_payload(status, 0xFF40, [0x30, 0, 0, 0, 0, 0, 0]);
    assert_eq!(
        decoder.decode(&frame),
        Err(FrameFault::OutOfRange {
            signal: "ControllerStatus.state",
            value: 3.0
        })
    );
    let frame = with_payload(status, 0xFF40, [0xC1, 0x01, 0, 0, 0, 0, 0]);
    assert_eq!(
        decoder.decode(&frame),
        Err(FrameFault::OutOfRange {
            signal: "ControllerStatus.safe_reason",
            value: 7.0
        })
    );
    let valves = Frame {
        id: MessageKind::ValveCommand.spec().id(&nodes),
        ..pump
    };
    // valve_b = 10001 · 1e-4
    let frame = with_payload(valves, 0xFF11, [0x00, 0, 0, 0x11, 0x27, 0, 0]);
    assert!(matches!(
        decoder.decode(&frame),
        Err(FrameFault::OutOfRange { signal: "ValveCommand.valve_b", value }) if (value - 1.0001).abs() < 1e-9
    ));
}

#[test]
fn out_of_range_and_non_finite_values_are_refused_not_clamped_and_do_not_advance_the_counter() {
    let mut encoder = Encoder::new(NodeIds::default());
    let cases = [
        (
            Message::PumpCommand {
                pump_current_ma: 3000.4,
            },
            "PumpCommand.pump_current_ma",
        ),
        (
            Message::PumpCommand {
                pump_current_ma: -3000.4,
            },
            "PumpCommand.pump_current_ma",
        ),
        (
            Message::ValveCommand {
                valve_a: 0.5,
                valve_b: -1e-9,
            },
            "ValveCommand.valve_b",
        ),
        (Message::Position { position_m: 1.31 }, "CylinderPosition.position_m"),
        (
            Message::Pressures {
                pressure_a_pa: 7e7,
                pressure_b_pa: 0.0,
            },
            "LinePressures.pressure_a_pa",
        ),
        (
            Message::Pressures {
                pressure_a_pa: 0.0,
                pressure_b_pa: -3e5,
            },
            "LinePressures.pressure_b_pa",
        ),
        (
            Message::ShaftSpeed {
                shaft_speed_rpm: 10_001.0,
            },
            "ShaftSpeed.shaft_speed_rpm",
        ),
        (
            Message::Setpoint {
                position_m: 0.5,
                velocity_m_per_s: -2.5,
            },
            "PositionSetpoint.velocity_m_per_s",
        ),
    ];
    for (message, signal) in cases {
        match encoder.encode(&message) {
            Err(FrameFault::OutOfRange { signal: s, .. }) => assert_eq!(s, signal),
            other => panic!("{message:?}: {other:?}"),
        }
    }
    for value in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert_eq!(
            encoder.encode(&Message::Setpoint {
                position_m: value,
                velocity_m_per_s: 0.0
            }),
            Err(FrameFault::NotFinite {
                signal: "PositionSetpoint.position_m"
            })
        );
        assert_eq!(
            encoder.encode(&Message::PumpCommand { pump_current_ma: value }),
            Err(FrameFault::NotFinite {
                signal: "PumpCommand.pump_current_ma"
            })
        );
    }
    // Nothing was sent, so the first frames that go out still count from 0.
    assert_eq!(pump_frame(&mut encoder, 0.0).data[1] & 0x0F, 0);
    let setpoint = encoder
        .encode(&Message::Setpoint {
            position_m: 0.5,
            velocity_m_per_s: 0.0,
        })
        .unwrap();
    assert_eq!(setpoint.data[1] & 0x0F, 0);
}

#[test]
fn fault_messages_name_the_message_the_signal_and_the_value() {
    let shown = [
        (FrameFault::UnknownId { id: 0x18FEF100 }, "18FEF100"),
        (
            FrameFault::Length {
                message: "PumpCommand",
                id: 0x0CFF1080,
                len: 7,
            },
            "PumpCommand (frame id 0CFF1080): data length 7",
        ),
        (FrameFault::Crc { message: "PumpCommand" }, "PumpCommand: CRC"),
        (
            FrameFault::RepeatedCounter {
                message: "ShaftSpeed",
                counter: 4,
            },
            "ShaftSpeed: alive counter 4 repeated",
        ),
        (
            FrameFault::SkippedCounter {
                message: "ShaftSpeed",
                expected: 5,
                got: 7,
            },
            "counter 7, expected 5",
        ),
        (
            FrameFault::OutOfRange {
                signal: "PumpCommand.pump_current_ma",
                value: 3001.0,
            },
            "PumpCommand.pump_current_ma = 3001",
        ),
        (
            FrameFault::NotFinite {
                signal: "CylinderPosition.position_m",
            },
            "CylinderPosition.position_m: not a finite",
        ),
    ];
    for (fault, expected) in shown {
        assert!(fault.to_string().contains(expected), "{fault}");
    }
}
