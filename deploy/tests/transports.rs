//! The transports of `bus::open`: memory, CAN over UDP on loopback, slcan over a real pty.
//! Every test talks only to 127.0.0.1 or ::1 (or a pty), in bounded loops.

use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use nix::pty::openpty;
use std::fs::File;
use std::io::{Read, Write};
use std::net::UdpSocket;
use std::os::fd::{AsFd, OwnedFd};
use std::time::{Duration, Instant};
use valveless_deploy::bus::{self, memory, slcan::NullModem, udp::UdpBus};
use valveless_deploy::frame::{Bus, BusError, Frame};
use valveless_deploy::messages::{Encoder, Message, NodeIds};

const WAIT: Duration = Duration::from_secs(2);

fn frames() -> Vec<Frame> {
    let mut encoder = Encoder::new(NodeIds::default());
    let mut frames: Vec<Frame> = [
        Message::PumpCommand {
            pump_current_ma: -1500.0,
        },
        Message::ValveCommand {
            valve_a: 0.25,
            valve_b: 1.0,
        },
        Message::Position { position_m: 0.254 },
    ]
    .iter()
    .map(|m| encoder.encode(m).unwrap())
    .collect();
    frames.push(Frame {
        id: Frame::MAX_ID,
        len: 0,
        data: [0; 8],
    });
    frames.push(Frame {
        id: 0,
        len: 3,
        data: [1, 2, 3, 0, 0, 0, 0, 0],
    });
    frames
}

/// Sends every frame of `frames()` from `a` and receives them on `b`, in order.
fn exchange(a: &mut dyn Bus, b: &mut dyn Bus) {
    for frame in frames() {
        a.send(&frame).unwrap();
    }
    for frame in frames() {
        assert_eq!(
            b.recv(WAIT).unwrap(),
            Some(frame),
            "{} → {}",
            a.describe(),
            b.describe()
        );
    }
}

fn assert_spec_error(spec: &str, expected: &str) {
    match bus::open(spec) {
        Err(BusError::Spec { spec: s, reason }) => {
            assert_eq!(s, spec);
            assert!(reason.contains(expected), "{spec}: {reason}");
            let shown = BusError::Spec { spec: s, reason }.to_string();
            assert!(shown.contains(spec), "{shown}");
        }
        Err(other) => panic!("{spec}: {other}"),
        Ok(bus) => panic!("{spec}: opened {}", bus.describe()),
    }
}

/// `recv` with nothing to receive waits its timeout, then returns `None`.
fn assert_recv_waits(bus: &mut dyn Bus, timeout: Duration) {
    let start = Instant::now();
    assert_eq!(bus.recv(timeout).unwrap(), None, "{}", bus.describe());
    let waited = start.elapsed();
    assert!(waited >= timeout, "{}: returned after {waited:?}", bus.describe());
    assert!(
        waited < timeout + Duration::from_secs(1),
        "{}: {waited:?}",
        bus.describe()
    );
}

#[test]
fn unknown_transports_and_a_socketcan_bus_without_the_feature_are_spec_errors() {
    assert_spec_error("can0", "unknown transport `can0`");
    assert_spec_error("serial:/dev/ttyACM0", "expected slcan:PATH");
    if cfg!(not(feature = "socketcan")) {
        assert_spec_error("socketcan:can0", "--features socketcan");
    }
}

// ---------------------------------------------------------------------------------------------
// memory

#[test]
fn a_memory_pair_carries_frames_both_ways_in_order() {
    let (mut a, mut b) = memory::pair();
    exchange(&mut a, &mut b);
    exchange(&mut b, &mut a);
    assert_recv_waits(&mut a, Duration::from_millis(30));
    assert_recv_waits(&mut b, Duration::ZERO);
}

#[test]
fn two_opens_of_one_memory_name_are_the_two_ends_of_one_bus() {
    let mut a = bus::open("memory:transports-test").unwrap();
    let mut b = bus::open("memory:transports-test").unwrap();
    let mut other = bus::open("memory:another-name").unwrap();
    exchange(a.as_mut(), b.as_mut());
    exchange(b.as_mut(), a.as_mut());
    assert_eq!(other.recv(Duration::ZERO).unwrap(), None);
    assert_eq!(a.describe(), "memory:transports-test");
}

#[test]
fn a_closed_memory_peer_is_an_io_error_after_what_it_sent_is_received() {
    let (mut a, mut b) = memory::pair();
    b.send(&frames()[0]).unwrap();
    drop(b);
    assert_eq!(a.recv(WAIT).unwrap(), Some(frames()[0]));
    assert!(matches!(a.recv(WAIT), Err(BusError::Io { .. })));
    assert!(matches!(a.send(&frames()[0]), Err(BusError::Io { .. })));
}

#[test]
fn a_memory_bus_whose_peer_does_not_receive_refuses_frames_past_its_queue() {
    let (mut a, _b) = memory::pair();
    for _ in 0..memory::QUEUE_FRAMES {
        a.send(&frames()[0]).unwrap();
    }
    assert!(matches!(a.send(&frames()[0]), Err(BusError::Io { .. })));
}

// ---------------------------------------------------------------------------------------------
// UDP (cannelloni)

/// Two free UDP ports on `ip`.
fn free_ports(ip: &str) -> (u16, u16) {
    let a = UdpSocket::bind((ip, 0)).unwrap();
    let b = UdpSocket::bind((ip, 0)).unwrap();
    (a.local_addr().unwrap().port(), b.local_addr().unwrap().port())
}

fn udp_pair(ip: &str, host: &str) -> (Box<dyn Bus>, Box<dyn Bus>) {
    let (pa, pb) = free_ports(ip);
    let a = bus::open(&format!("udp:{host}:{pa}={host}:{pb}")).unwrap();
    let b = bus::open(&format!("udp:{host}:{pb}={host}:{pa}")).unwrap();
    (a, b)
}

#[test]
fn a_udp_pair_on_ipv4_loopback_carries_frames_both_ways() {
    let (mut a, mut b) = udp_pair("127.0.0.1", "127.0.0.1");
    exchange(a.as_mut(), b.as_mut());
    exchange(b.as_mut(), a.as_mut());
    assert_recv_waits(a.as_mut(), Duration::from_millis(30));
    assert_recv_waits(b.as_mut(), Duration::ZERO);
}

#[test]
fn a_udp_pair_on_ipv6_loopback_carries_frames_both_ways() {
    let (mut a, mut b) = udp_pair("::1", "[::1]");
    exchange(a.as_mut(), b.as_mut());
    exchange(b.as_mut(), a.as_mut());
}

#[test]
fn a_udp_bus_sends_cannelloni_packets_with_a_rising_sequence_number() {
    let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
    peer.set_read_timeout(Some(WAIT)).unwrap();
    let mut bus = UdpBus::open("127.0.0.1:0".parse().unwrap(), peer.local_addr().unwrap()).unwrap();
    let frame = Frame {
        id: 0x18FF_4080,
        len: 2,
        data: [0xAB, 0xCD, 0, 0, 0, 0, 0, 0],
    };
    let mut buffer = [0u8; 64];
    for sequence in 0..3u8 {
        bus.send(&frame).unwrap();
        let (len, from) = peer.recv_from(&mut buffer).unwrap();
        assert_eq!(from, bus.local_addr());
        assert_eq!(
            &buffer[..len],
            [2, 0, sequence, 0, 1, 0x98, 0xFF, 0x40, 0x80, 2, 0xAB, 0xCD]
        );
    }
}

#[test]
fn a_malformed_udp_packet_from_the_peer_is_an_error_and_the_bus_goes_on() {
    let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut bus = UdpBus::open("127.0.0.1:0".parse().unwrap(), peer.local_addr().unwrap()).unwrap();
    let to = bus.local_addr();
    let good = [2, 0, 9, 0, 1, 0x8C, 0xFF, 0x10, 0x80, 1, 0x42];
    for bad in [
        &[2u8, 0][..],
        &[1, 0, 0, 0, 0],
        &[2, 1, 0, 0, 0],
        &good[..10],
        &[2, 0, 0, 0, 1, 0x8C, 0, 0, 0, 9],
    ] {
        peer.send_to(bad, to).unwrap();
        match bus.recv(WAIT) {
            Err(BusError::Malformed { bus: name, reason }) => {
                assert!(name.starts_with("udp:127.0.0.1:"), "{name}");
                assert!(!reason.is_empty());
            }
            other => panic!("{bad:02X?}: {other:?}"),
        }
    }
    peer.send_to(&good, to).unwrap();
    let frame = Frame {
        id: 0x0CFF_1080,
        len: 1,
        data: [0x42, 0, 0, 0, 0, 0, 0, 0],
    };
    assert_eq!(bus.recv(WAIT).unwrap(), Some(frame));
}

#[test]
fn udp_datagrams_from_other_addresses_are_ignored() {
    let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut bus = UdpBus::open("127.0.0.1:0".parse().unwrap(), peer.local_addr().unwrap()).unwrap();
    let packet = [2, 0, 0, 0, 1, 0x8C, 0xFF, 0x10, 0x80, 0];
    stranger.send_to(&packet, bus.local_addr()).unwrap();
    stranger.send_to(b"garbage", bus.local_addr()).unwrap();
    assert_recv_waits(&mut bus, Duration::from_millis(50));
    peer.send_to(&packet, bus.local_addr()).unwrap();
    assert_eq!(bus.recv(WAIT).unwrap().map(|f| f.id), Some(0x0CFF_1080));
}

#[test]
fn udp_specs_must_be_two_unicast_addresses() {
    assert_spec_error("udp:127.0.0.1:20000", "expected LOCAL=REMOTE");
    assert_spec_error("udp:127.0.0.1=127.0.0.1:20001", "LOCAL `127.0.0.1` is not an address");
    assert_spec_error("udp:127.0.0.1:0=localhost:20001", "REMOTE `localhost:20001`");
    assert_spec_error(
        "udp:127.0.0.1:0=224.0.0.1:20001",
        "REMOTE 224.0.0.1:20001 is a multicast",
    );
    assert_spec_error("udp:[::1]:0=[ff02::1]:20001", "multicast");
    assert_spec_error(
        "udp:239.1.1.1:20000=127.0.0.1:20001",
        "LOCAL 239.1.1.1:20000 is a multicast",
    );
    assert_spec_error("udp:127.0.0.1:0=255.255.255.255:20001", "broadcast");
    assert_spec_error("udp:127.0.0.1:0=0.0.0.0:20001", "unspecified");
    assert_spec_error("udp:127.0.0.1:0=127.0.0.1:0", "port 0");
    let holder = UdpSocket::bind("127.0.0.1:0").unwrap();
    let spec = format!("udp:{}=127.0.0.1:9", holder.local_addr().unwrap());
    assert!(
        matches!(bus::open(&spec), Err(BusError::Io { .. })),
        "{spec}: the port is taken"
    );
}

#[test]
fn a_udp_recv_returns_none_at_its_timeout_when_the_peer_is_not_up() {
    let (pa, pb) = free_ports("127.0.0.1");
    let mut bus = bus::open(&format!("udp:127.0.0.1:{pa}=127.0.0.1:{pb}")).unwrap();
    // Nobody listens on pb: the send succeeds (UDP) and no error comes back on receive.
    bus.send(&frames()[0]).unwrap();
    assert_recv_waits(bus.as_mut(), Duration::from_millis(50));
}

// ---------------------------------------------------------------------------------------------
// slcan over a pty

/// A pty: the master for the test to play the adapter, the slave's path for the bus.
struct Pty {
    master: File,
    path: String,
    _slave: OwnedFd,
}

fn pty() -> Pty {
    let pty = openpty(None, None).unwrap();
    let path = nix::unistd::ttyname(&pty.slave).unwrap().display().to_string();
    Pty {
        master: File::from(pty.master),
        path,
        _slave: pty.slave,
    }
}

impl Pty {
    /// Reads until `lines` carriage returns arrived (or `WAIT` passed).
    fn read_lines(&mut self, lines: usize) -> String {
        let deadline = Instant::now() + WAIT;
        let mut text = Vec::new();
        while text.iter().filter(|&&b| b == b'\r').count() < lines && Instant::now() < deadline {
            let mut fds = [PollFd::new(self.master.as_fd(), PollFlags::POLLIN)];
            if poll(&mut fds, PollTimeout::from(100u16)).unwrap() > 0 {
                let mut chunk = [0u8; 256];
                let n = self.master.read(&mut chunk).unwrap();
                text.extend_from_slice(&chunk[..n]);
            }
        }
        String::from_utf8(text).unwrap()
    }

    fn write(&mut self, text: &[u8]) {
        self.master.write_all(text).unwrap();
    }
}

#[test]
fn slcan_opens_the_channel_then_sends_extended_frames_as_t_lines() {
    let mut pty = pty();
    let mut bus = bus::open(&format!("slcan:{}", pty.path)).unwrap();
    assert_eq!(pty.read_lines(3), "C\rS6\rO\r");
    for frame in frames() {
        bus.send(&frame).unwrap();
    }
    assert_eq!(
        pty.read_lines(5),
        // CRCs from python's crccheck.crc.Crc8SaeJ1850 over data ID and bytes 1–7.
        "T0CFF10808690024FA00000000\rT0CFF118086600C40910270000\rT0CFF20818AD0030E003000000\r\
         T1FFFFFFF0\rT000000003010203\r"
    );
    let at_250k = bus::open(&format!("slcan:{},bitrate=250000", pty.path)).unwrap();
    assert_eq!(pty.read_lines(3), "C\rS5\rO\r");
    assert_eq!(at_250k.describe(), format!("slcan:{}", pty.path));
}

#[test]
fn slcan_receives_t_lines_and_skips_replies_commands_and_other_frames() {
    let mut pty = pty();
    let mut bus = bus::open(&format!("slcan:{}", pty.path)).unwrap();
    pty.read_lines(3);
    pty.write(b"\rz\rZ\r\x07V1013\rO\rS6\rt1232AABB\rR0CFF10800\r\nT0CFF10803A900D2\r");
    let expected = Frame {
        id: 0x0CFF_1080,
        len: 3,
        data: [0xA9, 0, 0xD2, 0, 0, 0, 0, 0],
    };
    assert_eq!(bus.recv(WAIT).unwrap(), Some(expected));
    // A line that arrives in pieces.
    pty.write(b"T1FFFF");
    assert_eq!(bus.recv(Duration::from_millis(20)).unwrap(), None);
    pty.write(b"FFF10F\r");
    let expected = Frame {
        id: 0x1FFF_FFFF,
        len: 1,
        data: [0x0F, 0, 0, 0, 0, 0, 0, 0],
    };
    assert_eq!(bus.recv(WAIT).unwrap(), Some(expected));
    assert_recv_waits(bus.as_mut(), Duration::from_millis(30));
}

#[test]
fn malformed_slcan_lines_are_errors_and_the_stream_goes_on() {
    let mut pty = pty();
    let mut bus = bus::open(&format!("slcan:{}", pty.path)).unwrap();
    pty.read_lines(3);
    for bad in [
        &b"T0CFF10809\r"[..],
        b"T0CFF10802AA\r",
        b"TXYZ\r",
        b"T2FFFFFFF0\r",
        b"#?\r",
    ] {
        pty.write(bad);
        match bus.recv(WAIT) {
            Err(BusError::Malformed { reason, .. }) => assert!(reason.contains("line `"), "{reason}"),
            other => panic!("{}: {other:?}", bad.escape_ascii()),
        }
    }
    pty.write(&[b'7'; 100]);
    assert!(
        matches!(bus.recv(WAIT), Err(BusError::Malformed { reason, .. }) if reason.contains("without a line terminator"))
    );
    pty.write(b"\rT0CFF10800\r");
    assert_eq!(bus.recv(WAIT).unwrap().map(|f| (f.id, f.len)), Some((0x0CFF_1080, 0)));
}

#[test]
fn a_closed_slcan_device_is_an_io_error() {
    let pty = pty();
    let mut bus = bus::open(&format!("slcan:{}", pty.path)).unwrap();
    drop(pty);
    let deadline = Instant::now() + WAIT;
    let error = loop {
        match bus.recv(Duration::from_millis(50)) {
            Err(error) => break error,
            Ok(_) => assert!(Instant::now() < deadline, "no error after the pty closed"),
        }
    };
    assert!(matches!(error, BusError::Io { .. }), "{error}");
}

#[test]
fn two_slcan_hosts_on_a_null_modem_exchange_frames_both_ways() {
    let modem = NullModem::new().unwrap();
    let [a, b] = modem.paths();
    let mut a = bus::open(&format!("slcan:{a}")).unwrap();
    let mut b = bus::open(&format!("slcan:{b}")).unwrap();
    // Each skips the other's C, S6 and O.
    exchange(a.as_mut(), b.as_mut());
    exchange(b.as_mut(), a.as_mut());
    assert_recv_waits(a.as_mut(), Duration::from_millis(30));
}

#[test]
fn slcan_specs_need_a_tty_path_and_a_known_bitrate() {
    assert_spec_error("slcan:", "no device path");
    assert_spec_error("slcan:/dev/null", "not a serial device");
    let pty = pty();
    assert_spec_error(
        &format!("slcan:{},bitrate=123", pty.path),
        "bitrate 123: must be one of",
    );
    assert_spec_error(&format!("slcan:{},bitrate=fast", pty.path), "bitrate fast");
    assert_spec_error(&format!("slcan:{},parity=odd", pty.path), "unknown option `parity=odd`");
    assert!(matches!(
        bus::open("slcan:/dev/no-such-adapter"),
        Err(BusError::Io { .. })
    ));
}
