//! SocketCAN (Linux kernel CAN: vcan0, can0, ...) through the socketcan crate.
//!
//! The pipeline reads byte streams; this transport passes each kernel frame, with its
//! receive time (`SO_TIMESTAMPNS`), as one fixed-size record ([`crate::protocol::kframe`]:
//! the kernel's `struct can_frame` and the time), which the CAN codecs hand straight to the
//! CAN decoder; records written to it go onto the bus as frames. A small task pumps between
//! the socket and one end of an in-memory duplex stream; the caller gets the other end. The
//! stream ends (EOF) when the interface goes away.

use crate::protocol::can::CanFrame;
use crate::protocol::kframe::{self, KernelFrame, RecordReader};
use socketcan::{EmbeddedFrame, ExtendedId, Id, SocketOptions, StandardId};
use std::future::Future;
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};

fn from_kernel(f: &socketcan::CanFrame) -> CanFrame {
    let (id, extended) = match f.id() {
        Id::Standard(s) => (u32::from(s.as_raw()), false),
        Id::Extended(e) => (e.as_raw(), true),
    };
    let mut data = [0u8; 8];
    let d = f.data();
    data[..d.len().min(8)].copy_from_slice(&d[..d.len().min(8)]);
    CanFrame {
        id,
        extended,
        remote: f.is_remote_frame(),
        len: f.dlc().min(8) as u8,
        data,
    }
}

fn to_kernel(f: &CanFrame) -> Option<socketcan::CanFrame> {
    let id: Id = if f.extended {
        Id::Extended(ExtendedId::new(f.id)?)
    } else {
        Id::Standard(StandardId::new(u16::try_from(f.id).ok()?)?)
    };
    if f.remote {
        socketcan::CanFrame::new_remote(id, usize::from(f.len))
    } else {
        socketcan::CanFrame::new(id, f.data())
    }
}

/// The frame record stream of a SocketCAN interface. Shutting it down (`AsyncWriteExt::shutdown`)
/// waits until everything written has gone out on the bus.
pub struct CanLink {
    stream: DuplexStream,
    pump: Option<tokio::task::JoinHandle<()>>,
    tx_dropped: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl CanLink {
    /// A count of the frames written to the link that the kernel would not queue (a full
    /// transmit queue, ENOBUFS) and were dropped: shared, it keeps counting while the link
    /// runs.
    pub fn tx_dropped(&self) -> std::sync::Arc<std::sync::atomic::AtomicU64> {
        self.tx_dropped.clone()
    }
}

impl tokio::io::AsyncRead for CanLink {
    fn poll_read(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
        buf: &mut tokio::io::ReadBuf<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        std::pin::Pin::new(&mut self.stream).poll_read(cx, buf)
    }
}

impl tokio::io::AsyncWrite for CanLink {
    fn poll_write(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
        buf: &[u8],
    ) -> std::task::Poll<std::io::Result<usize>> {
        std::pin::Pin::new(&mut self.stream).poll_write(cx, buf)
    }
    fn poll_flush(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        std::pin::Pin::new(&mut self.stream).poll_flush(cx)
    }
    fn poll_shutdown(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        use std::task::Poll;
        if let Poll::Ready(Err(e)) = std::pin::Pin::new(&mut self.stream).poll_shutdown(cx) {
            return Poll::Ready(Err(e));
        }
        // The pump sees the end of our writes, sends what is left, and ends.
        if let Some(p) = self.pump.as_mut() {
            match std::pin::Pin::new(p).poll(cx) {
                Poll::Pending => return Poll::Pending,
                Poll::Ready(_) => self.pump = None,
            }
        }
        Poll::Ready(Ok(()))
    }
}

/// Opens `iface` (error frames on) and returns its frame record stream. Must run inside a tokio
/// runtime.
pub fn open(iface: &str) -> std::io::Result<CanLink> {
    let sock = socketcan::tokio::CanSocket::open(iface)
        .map_err(|e| std::io::Error::new(e.kind(), format!("{iface}: {e}")))?;
    sock.set_error_filter_accept_all()?;
    // Kernel receive timestamps (SO_TIMESTAMPNS) where the socket gives them.
    let _ = sock.set_recv_timestamp(true);
    deepen_receive_queue(&sock);
    let (ours, theirs) = tokio::io::duplex(1 << 16);
    let tx_dropped = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let pump = tokio::spawn(pump(sock, theirs, tx_dropped.clone()));
    Ok(CanLink {
        stream: ours,
        pump: Some(pump),
        tx_dropped,
    })
}

/// The receive queue asked for, in bytes of kernel socket buffer (about 1 kB per frame, so
/// some 8000 frames: over a second of a busy 1 Mbit/s bus). The default (212992 bytes, about
/// 200 frames) overflows when a loaded host stalls the reader for 40 ms at 1 kHz.
pub const RECV_BUFFER_BYTES: i32 = 8 << 20;

/// Asks for [`RECV_BUFFER_BYTES`] of receive queue, as `candump -r` does: forced where the
/// process may (CAP_NET_ADMIN), else as much as `net.core.rmem_max` allows. A refusal keeps
/// the kernel's default; frames lost to an overflow still show as sequence gaps.
fn deepen_receive_queue(sock: &socketcan::tokio::CanSocket) {
    use nix::libc::{SO_RCVBUF, SO_RCVBUFFORCE, SOL_SOCKET};
    use socketcan::SocketOptions;
    if sock
        .set_socket_option_int(SOL_SOCKET, SO_RCVBUFFORCE, RECV_BUFFER_BYTES)
        .is_err()
    {
        let _ = sock.set_socket_option_int(SOL_SOCKET, SO_RCVBUF, RECV_BUFFER_BYTES);
    }
}

/// Creates the virtual interface `iface` if it does not exist and brings it up (needs
/// CAP_NET_ADMIN). Returns whether it created it.
pub fn ensure_vcan(iface: &str) -> std::io::Result<bool> {
    let fail = |what: &str, e: &dyn std::fmt::Display| {
        std::io::Error::other(format!("{iface}: {what}: {e}"))
    };
    if let Ok(i) = socketcan::CanInterface::open(iface) {
        i.bring_up().map_err(|e| fail("cannot bring up", &e))?;
        return Ok(false);
    }
    let i = socketcan::CanInterface::create_vcan(iface, None)
        .map_err(|e| fail("cannot create a vcan interface", &e))?;
    i.bring_up().map_err(|e| fail("cannot bring up", &e))?;
    Ok(true)
}

async fn pump(
    sock: socketcan::tokio::CanSocket,
    stream: DuplexStream,
    tx_dropped: std::sync::Arc<std::sync::atomic::AtomicU64>,
) {
    let (mut rd, mut wr) = tokio::io::split(stream);
    let mut reader = RecordReader::new();
    let mut buf = vec![0u8; 4096];
    let mut rec = Vec::with_capacity(kframe::RECORD_LEN);
    loop {
        tokio::select! {
            f = sock.read_frame_with_timestamps() => {
                let Ok((f, ts)) = f else { break };
                let time_ns = ts.socket.and_then(|t| {
                    t.duration_since(std::time::UNIX_EPOCH).ok().map(|d| d.as_nanos() as i64)
                });
                rec.clear();
                kframe::write(&from_socket(&f), time_ns, &mut rec);
                if wr.write_all(&rec).await.is_err() {
                    break;
                }
            }
            n = rd.read(&mut buf) => {
                let n = match n {
                    Ok(0) | Err(_) => break,
                    Ok(n) => n,
                };
                reader.push(&buf[..n]);
                while let Some(r) = reader.poll() {
                    // A record that holds no frame is not sent (our codecs write none).
                    let Some(k) = r.ok().and_then(|(f, _)| to_socket(&f)) else { continue };
                    // A full transmit queue (ENOBUFS) drops the frame, counted (and the
                    // sequence numbers show it at the other end). An error frame written
                    // (the simulator's injected bus-off) goes onto the interface, where vcan
                    // loops it back to every reader.
                    if sock.write_frame(k).await.is_err() {
                        tx_dropped.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                }
            }
        }
    }
}

/// The frame the kernel handed over.
fn from_socket(f: &socketcan::CanFrame) -> KernelFrame {
    match f {
        socketcan::CanFrame::Error(e) => {
            let mut data = [0u8; 8];
            let d = e.data();
            data[..d.len().min(8)].copy_from_slice(&d[..d.len().min(8)]);
            KernelFrame::Error {
                class: e.error_bits(),
                data,
            }
        }
        other => KernelFrame::Data(from_kernel(other)),
    }
}

/// The socket's frame for `f`; `None` for an identifier or error class it cannot carry.
fn to_socket(f: &KernelFrame) -> Option<socketcan::CanFrame> {
    match f {
        KernelFrame::Data(d) => to_kernel(d),
        KernelFrame::Error { class, data } => socketcan::CanErrorFrame::new_error(*class, data)
            .ok()
            .map(socketcan::CanFrame::Error),
    }
}
