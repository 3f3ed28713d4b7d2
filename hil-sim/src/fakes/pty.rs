//! A pseudo-terminal pair standing in for a USB serial device: raw mode on both ends, the slave
//! exposed at a stable symlink (as a udev rule would), the link removed when the device goes.

use nix::fcntl::{fcntl, FcntlArg, OFlag};
use nix::poll::{poll, PollFd, PollFlags};
use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
use std::io;
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum PtyError {
    #[error("cannot create a pseudo-terminal: {0}")]
    Create(#[from] nix::Error),
    #[error("cannot create the link {path}: {source}")]
    Link { path: PathBuf, source: io::Error },
    #[error("pseudo-terminal I/O: {0}")]
    Io(nix::Error),
}

/// The fake's end of a pty pair. Dropping it closes both ends and removes the link, which is
/// what a client sees when a USB device is unplugged.
pub struct Pty {
    master: OwnedFd,
    /// Held open so reads on the master do not fail with EIO whenever no client has the slave
    /// open (doc: "Lifetime of the pty").
    _slave: OwnedFd,
    slave_path: PathBuf,
    link: PathBuf,
}

impl Pty {
    pub fn create(link: &Path) -> Result<Self, PtyError> {
        let pair = nix::pty::openpty(None, None)?;
        for fd in [&pair.master, &pair.slave] {
            let mut t = tcgetattr(fd)?;
            cfmakeraw(&mut t);
            tcsetattr(fd, SetArg::TCSANOW, &t)?;
        }
        // Non-blocking master: output nobody reads is dropped instead of stalling the fake.
        let flags = OFlag::from_bits_truncate(fcntl(&pair.master, FcntlArg::F_GETFL)?);
        fcntl(&pair.master, FcntlArg::F_SETFL(flags | OFlag::O_NONBLOCK))?;
        let slave_path = nix::unistd::ttyname(&pair.slave)?;
        let link_err = |source| PtyError::Link {
            path: link.to_owned(),
            source,
        };
        if let Some(dir) = link.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(link_err)?;
        }
        // A stale link from an earlier run that did not clean up.
        if link
            .symlink_metadata()
            .is_ok_and(|m| m.file_type().is_symlink())
        {
            std::fs::remove_file(link).map_err(link_err)?;
        }
        std::os::unix::fs::symlink(&slave_path, link).map_err(link_err)?;
        Ok(Self {
            master: pair.master,
            _slave: pair.slave,
            slave_path,
            link: link.to_owned(),
        })
    }

    /// The `/dev/pts/N` the link points to.
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// Reads what the client sent, waiting at most `timeout`; 0 when nothing came.
    pub fn read(&self, buf: &mut [u8], timeout: Duration) -> Result<usize, PtyError> {
        let ms = u16::try_from(timeout.as_millis()).unwrap_or(u16::MAX);
        let mut fds = [PollFd::new(self.master.as_fd(), PollFlags::POLLIN)];
        match poll(&mut fds, ms) {
            Ok(0) | Err(nix::Error::EINTR) => return Ok(0),
            Ok(_) => {}
            Err(e) => return Err(PtyError::Io(e)),
        }
        match nix::unistd::read(&self.master, buf) {
            Ok(n) => Ok(n),
            Err(nix::Error::EAGAIN | nix::Error::EINTR) => Ok(0),
            Err(e) => Err(PtyError::Io(e)),
        }
    }

    /// Writes `data`, waiting up to `patience` for room; what does not fit is dropped, as a
    /// device's output is when the host does not read it. Returns the bytes written.
    pub fn write(&self, data: &[u8], patience: Duration) -> Result<usize, PtyError> {
        let mut done = 0;
        let deadline = std::time::Instant::now() + patience;
        while done < data.len() {
            match nix::unistd::write(&self.master, &data[done..]) {
                Ok(n) => done += n,
                Err(nix::Error::EAGAIN) => {
                    let left = deadline.saturating_duration_since(std::time::Instant::now());
                    if left.is_zero() {
                        break;
                    }
                    let ms = u16::try_from(left.as_millis().max(1)).unwrap_or(u16::MAX);
                    let mut fds = [PollFd::new(self.master.as_fd(), PollFlags::POLLOUT)];
                    match poll(&mut fds, ms) {
                        Ok(_) | Err(nix::Error::EINTR) => {}
                        Err(e) => return Err(PtyError::Io(e)),
                    }
                }
                Err(nix::Error::EINTR) => {}
                Err(e) => return Err(PtyError::Io(e)),
            }
        }
        Ok(done)
    }
}

impl Drop for Pty {
    fn drop(&mut self) {
        // Only our own link: a newer fake may already own the path.
        if std::fs::read_link(&self.link).is_ok_and(|t| t == self.slave_path) {
            let _ = std::fs::remove_file(&self.link);
        }
    }
}
