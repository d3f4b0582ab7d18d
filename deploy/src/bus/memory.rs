//! An in-process bus: two ends joined by channels, for tests and for running the controller
//! and the plant as threads of one process.
//!
//! [`pair`] makes two joined ends; `open("memory:NAME")` ([`open`]) joins the two ends that
//! open the same name: the first open makes the pair and keeps the second end under `NAME`,
//! the second open takes it (a third opens a new pair). `memory` alone is the name `default`.
//! A frame sent is received by the other end only, in order; each direction queues at most
//! [`QUEUE_FRAMES`] frames, beyond which `send` fails rather than grow without bound.

use super::io_error;
use crate::frame::{Bus, BusError, Frame};
use std::collections::HashMap;
use std::io;
use std::sync::mpsc::{self, RecvTimeoutError, TrySendError};
use std::sync::{Mutex, PoisonError};
use std::time::Duration;

/// Frames one direction holds before `send` fails.
pub const QUEUE_FRAMES: usize = 4096;

/// One end of an in-process bus.
#[derive(Debug)]
pub struct MemoryBus {
    name: String,
    tx: mpsc::SyncSender<Frame>,
    rx: mpsc::Receiver<Frame>,
}

/// Two joined ends: what one sends, the other receives.
pub fn pair() -> (MemoryBus, MemoryBus) {
    named_pair("pair")
}

/// The end of `memory:NAME` (see the [module docs](self)).
pub fn open(name: &str) -> MemoryBus {
    static WAITING: Mutex<Option<HashMap<String, MemoryBus>>> = Mutex::new(None);
    let name = if name.is_empty() { "default" } else { name };
    // A panic elsewhere cannot leave the map half-updated: insert and remove are single steps.
    let mut waiting = WAITING.lock().unwrap_or_else(PoisonError::into_inner);
    let waiting = waiting.get_or_insert_with(HashMap::new);
    if let Some(end) = waiting.remove(name) {
        return end;
    }
    let (first, second) = named_pair(name);
    waiting.insert(name.to_owned(), second);
    first
}

fn named_pair(name: &str) -> (MemoryBus, MemoryBus) {
    let (a_tx, b_rx) = mpsc::sync_channel(QUEUE_FRAMES);
    let (b_tx, a_rx) = mpsc::sync_channel(QUEUE_FRAMES);
    let end = |tx, rx| MemoryBus {
        name: format!("memory:{name}"),
        tx,
        rx,
    };
    (end(a_tx, a_rx), end(b_tx, b_rx))
}

impl Bus for MemoryBus {
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        self.tx.try_send(*frame).map_err(|error| {
            let (kind, what) = match error {
                TrySendError::Full(_) => (
                    io::ErrorKind::WouldBlock,
                    format!("the other end is not receiving ({QUEUE_FRAMES} frames queued)"),
                ),
                TrySendError::Disconnected(_) => (io::ErrorKind::BrokenPipe, "the other end is closed".to_owned()),
            };
            io_error(&self.name, io::Error::new(kind, what))
        })
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, BusError> {
        match self.rx.recv_timeout(timeout) {
            Ok(frame) => Ok(Some(frame)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(io_error(
                &self.name,
                io::Error::new(io::ErrorKind::ConnectionAborted, "the other end is closed"),
            )),
        }
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}
