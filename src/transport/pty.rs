//! A pseudo-tty whose master end we hold (the simulated board's side of the "cable").

use nix::fcntl::{FcntlArg, OFlag, fcntl};
use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};
use std::io;
use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};
use tokio::net::unix::pipe;

/// The master end of a pseudo-tty in raw mode. Its slave path is what a bridge opens.
/// The slave is kept open here too, so that the master never sees a hang-up when a bridge
/// closes its end and another can open it later.
pub struct Pty {
    // The master fd, registered twice with the reactor (a dup each way): tokio's pipe
    // halves are plain non-blocking fd wrappers and work for a pty master as well.
    rx: pipe::Receiver,
    tx: pipe::Sender,
    _slave: OwnedFd,
    path: PathBuf,
}

fn io_err(e: nix::Error) -> io::Error {
    io::Error::from_raw_os_error(e as i32)
}

impl Pty {
    /// Opens a new pty pair in raw mode (no echo, no line editing).
    pub fn open() -> io::Result<Pty> {
        let p = nix::pty::openpty(None, None).map_err(io_err)?;
        let mut t = tcgetattr(&p.slave).map_err(io_err)?;
        cfmakeraw(&mut t);
        tcsetattr(&p.slave, SetArg::TCSANOW, &t).map_err(io_err)?;
        let path = nix::unistd::ttyname(&p.slave).map_err(io_err)?;
        let flags = fcntl(&p.master, FcntlArg::F_GETFL).map_err(io_err)?;
        fcntl(
            &p.master,
            FcntlArg::F_SETFL(OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK),
        )
        .map_err(io_err)?;
        let dup = nix::unistd::dup(&p.master).map_err(io_err)?;
        Ok(Pty {
            rx: pipe::Receiver::from_owned_fd_unchecked(dup)?,
            tx: pipe::Sender::from_owned_fd_unchecked(p.master)?,
            _slave: p.slave,
            path,
        })
    }

    /// Path of the slave end (e.g. `/dev/pts/3`).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Waits until bytes can be read.
    pub async fn readable(&self) -> io::Result<()> {
        self.rx.readable().await
    }

    /// Waits until bytes can be written.
    pub async fn writable(&self) -> io::Result<()> {
        self.tx.writable().await
    }

    /// Reads what is there without waiting; `Ok(0)` when nothing is.
    pub fn try_read(&self, buf: &mut [u8]) -> io::Result<usize> {
        match self.rx.try_read(buf) {
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => Ok(0),
            r => r,
        }
    }

    /// Writes what fits without waiting; returns the bytes written.
    pub fn try_write(&self, buf: &[u8]) -> io::Result<usize> {
        match self.tx.try_write(buf) {
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => Ok(0),
            r => r,
        }
    }
}

/// A symlink to a pty path that is removed when dropped.
pub struct Link(PathBuf);

impl Link {
    /// Makes `link` point at `target`, replacing an existing symlink (never a regular file).
    pub fn create(link: &Path, target: &Path) -> io::Result<Link> {
        if let Ok(m) = std::fs::symlink_metadata(link) {
            if m.file_type().is_symlink() {
                std::fs::remove_file(link)?;
            } else {
                return Err(io::Error::new(
                    io::ErrorKind::AlreadyExists,
                    format!("{} exists and is not a symlink", link.display()),
                ));
            }
        }
        std::os::unix::fs::symlink(target, link)?;
        Ok(Link(link.to_path_buf()))
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}
