//! The simulator's camera: frames arrive over a Unix-domain socket in the camera-link records
//! (`shared::camera_link`, `docs/camera-link.md`). The client reconnects after the simulator
//! restarts and skips damaged records, reporting each as an error the capture thread counts.

use super::{Camera, CameraError, Frame};
use shared::camera_link::{Decoder, LinkError, Message, CAMERA_LINK_VERSION};
use std::io::{ErrorKind, Read};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::time::Duration;

/// Longest a read waits: the capture thread checks for a stop request this often.
pub const READ_TIMEOUT: Duration = Duration::from_millis(500);

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("cannot connect to {path}: {source}")]
    Connect {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: no frame within {limit:?}", limit = READ_TIMEOUT)]
    Timeout { path: PathBuf },
    #[error("{path}: the simulator closed the connection")]
    Disconnected { path: PathBuf },
    #[error("{path}: {error}")]
    Corrupt { path: PathBuf, error: LinkError },
    #[error(
        "{path}: the simulator speaks camera-link version {got}, this robot {CAMERA_LINK_VERSION}"
    )]
    Version { path: PathBuf, got: u32 },
}

impl SimError {
    pub fn is_disconnect(&self) -> bool {
        matches!(
            self,
            Self::Connect { .. }
                | Self::Disconnected { .. }
                | Self::Io { .. }
                | Self::Version { .. }
        )
    }
}

pub struct SimCamera {
    path: PathBuf,
    stream: Option<UnixStream>,
    decoder: Decoder,
    buf: Vec<u8>,
}

impl SimCamera {
    /// Connects on the first `next_frame`.
    pub fn new(path: PathBuf) -> Self {
        Self {
            path,
            stream: None,
            decoder: Decoder::new(),
            buf: vec![0; 64 * 1024],
        }
    }

    fn connect(&mut self) -> Result<(), SimError> {
        let connect = |source| SimError::Connect {
            path: self.path.clone(),
            source,
        };
        let stream = UnixStream::connect(&self.path).map_err(connect)?;
        stream
            .set_read_timeout(Some(READ_TIMEOUT))
            .map_err(connect)?;
        // A new connection starts a new record stream.
        self.decoder = Decoder::new();
        self.stream = Some(stream);
        Ok(())
    }

    fn drop_connection(&mut self) {
        self.stream = None;
    }
}

impl Camera for SimCamera {
    fn next_frame(&mut self) -> Result<Frame, CameraError> {
        if self.stream.is_none() {
            self.connect()?;
        }
        loop {
            match self.decoder.next_message() {
                Ok(Some(Message::Hello { version, .. })) => {
                    if version != CAMERA_LINK_VERSION {
                        self.drop_connection();
                        return Err(SimError::Version {
                            path: self.path.clone(),
                            got: version,
                        }
                        .into());
                    }
                }
                Ok(Some(Message::Frame(f))) => {
                    return Ok(Frame {
                        stamp_ns: f.stamp_ns,
                        seq: f.seq,
                        width: f.width,
                        height: f.height,
                        jpeg: f.jpeg,
                    })
                }
                Ok(None) => {}
                Err(error) => {
                    return Err(SimError::Corrupt {
                        path: self.path.clone(),
                        error,
                    }
                    .into())
                }
            }
            let Some(stream) = self.stream.as_mut() else {
                return Err(SimError::Disconnected {
                    path: self.path.clone(),
                }
                .into());
            };
            match stream.read(&mut self.buf) {
                Ok(0) => {
                    self.drop_connection();
                    return Err(SimError::Disconnected {
                        path: self.path.clone(),
                    }
                    .into());
                }
                Ok(n) => self.decoder.push(&self.buf[..n]),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return Err(SimError::Timeout {
                        path: self.path.clone(),
                    }
                    .into())
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(source) => {
                    self.drop_connection();
                    return Err(SimError::Io {
                        path: self.path.clone(),
                        source,
                    }
                    .into());
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::camera_link::{encode, FrameMsg};
    use std::io::Write;
    use std::os::unix::net::UnixListener;

    fn record(seq: u64) -> Vec<u8> {
        let mut out = Vec::new();
        encode(
            &Message::Frame(FrameMsg {
                seq,
                stamp_ns: 40 + seq,
                width: 4,
                height: 2,
                jpeg: vec![seq as u8; 100],
            }),
            &mut out,
        )
        .unwrap();
        out
    }

    #[test]
    fn frames_then_a_corrupt_record_then_a_closed_socket_then_a_reconnect() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cam.sock");
        let mut cam = SimCamera::new(path.clone());
        let e = cam.next_frame().unwrap_err();
        assert!(
            e.is_disconnect() && e.to_string().contains("cannot connect"),
            "{e}"
        );

        let listener = UnixListener::bind(&path).unwrap();
        let server = std::thread::spawn(move || {
            let (mut s, _) = listener.accept().unwrap();
            let mut bad = record(2);
            bad[20] ^= 0xff;
            let wire = [record(1), bad, record(3)].concat();
            s.write_all(&wire).unwrap();
            drop(s);
            let (mut s, _) = listener.accept().unwrap();
            s.write_all(&record(7)).unwrap();
        });
        let first = cam.next_frame().unwrap();
        assert_eq!((first.seq, first.stamp_ns, first.jpeg.len()), (1, 41, 100));
        let e = cam.next_frame().unwrap_err();
        assert!(!e.is_disconnect() && e.to_string().contains("CRC"), "{e}");
        // The decoder skips the damaged record's remains, then finds frame 3.
        let third = loop {
            match cam.next_frame() {
                Ok(f) => break f,
                Err(e) => assert!(!e.is_disconnect(), "{e}"),
            }
        };
        assert_eq!(third.seq, 3);
        let e = cam.next_frame().unwrap_err();
        assert!(e.is_disconnect(), "{e}");
        assert_eq!(cam.next_frame().unwrap().seq, 7);
        server.join().unwrap();
    }
}
