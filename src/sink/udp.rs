//! Live JSON over UDP for plotting tools (PlotJuggler's UDP server with its JSON parser):
//! one object per sample with a numeric `timestamp` in seconds (board time mapped to host
//! UNIX time) and named fields (`rate_dps/<gyro>`, `fused_dps`, ...), batched as a JSON array
//! of up to `batch` samples per datagram at high rates (PlotJuggler reads arrays since
//! PR #1285; `batch` 1 sends bare objects for older versions).

use crate::pipeline::record::{EstimateFields, Named, PlotRecord, SampleRecord};
use crate::pipeline::{CalibratedSample, Event, Output};
use std::net::{ToSocketAddrs, UdpSocket};

/// Largest datagram payload sent, bytes (a batch is cut earlier when it would exceed it).
pub const MAX_DATAGRAM: usize = 8192;

/// A UDP JSON stream.
pub struct UdpJsonSink {
    socket: UdpSocket,
    batch: usize,
    names: Vec<String>,
    pending: Vec<String>,
    bytes: usize,
    /// Datagrams sent.
    pub datagrams: u64,
    /// Datagrams the kernel refused (nobody listening is not an error for UDP; a full buffer
    /// is), counted, never fatal.
    pub send_errors: u64,
}

impl UdpJsonSink {
    /// Sends to `target` (`HOST:PORT`), `batch` samples per datagram (at least 1).
    pub fn new(target: &str, batch: usize) -> std::io::Result<UdpJsonSink> {
        let addr = target
            .to_socket_addrs()?
            .next()
            .ok_or_else(|| std::io::Error::other(format!("{target}: no address")))?;
        let bind = if addr.is_ipv4() {
            "0.0.0.0:0"
        } else {
            "[::]:0"
        };
        let socket = UdpSocket::bind(bind)?;
        socket.connect(addr)?;
        Ok(UdpJsonSink {
            socket,
            batch: batch.max(1),
            names: Vec::new(),
            pending: Vec::new(),
            bytes: 0,
            datagrams: 0,
            send_errors: 0,
        })
    }

    fn send(&mut self) {
        if self.pending.is_empty() {
            return;
        }
        let payload = if self.batch == 1 && self.pending.len() == 1 {
            self.pending[0].clone()
        } else {
            format!("[{}]", self.pending.join(","))
        };
        match self.socket.send(payload.as_bytes()) {
            Ok(_) => self.datagrams += 1,
            Err(_) => self.send_errors += 1,
        }
        self.pending.clear();
        self.bytes = 0;
    }
}

impl UdpJsonSink {
    fn sample(&mut self, s: &CalibratedSample) {
        let names = &self.names;
        let named = |v| Named { names, values: v };
        let healthy: Vec<u8> = s.estimate.as_ref().map_or_else(Vec::new, |e| {
            (0..e.drift_dps.len())
                .map(|i| u8::from(e.isolated_mask >> i & 1 == 0))
                .collect()
        });
        let record = PlotRecord {
            timestamp: s.host_time_ns as f64 * 1e-9,
            board_time_s: s.board_time_ns as f64 * 1e-9,
            sample: SampleRecord::of(s, named),
            estimate: s.estimate.as_ref().map(|e| EstimateFields::of(e, named)),
            healthy: s.estimate.is_some().then_some(Named {
                names,
                values: &healthy,
            }),
        };
        let Ok(text) = serde_json::to_string(&record) else {
            self.send_errors += 1;
            return;
        };
        if self.bytes + text.len() + 2 > MAX_DATAGRAM {
            self.send();
        }
        self.bytes += text.len() + 1;
        self.pending.push(text);
        if self.pending.len() >= self.batch {
            self.send();
        }
    }
}

impl Output for UdpJsonSink {
    fn event(&mut self, ev: &Event<'_>) -> std::io::Result<()> {
        match ev {
            Event::Board(b) => self.names = b.channels.iter().map(|c| c.name.clone()).collect(),
            Event::Sample(s) => self.sample(s),
            _ => {}
        }
        Ok(())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.send();
        Ok(())
    }
}
