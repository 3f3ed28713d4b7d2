//! The serial link under both drivers: reads with a deadline, and every failure other than a
//! timeout reported as a lost device so the driver reopens it.

use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum PortError {
    #[error("cannot open {path}: {reason}")]
    Open {
        path: PathBuf,
        reason: serialport::Error,
    },
    /// EIO/ENODEV/hang-up/EOF: the device went away (USB unplug, pty closed).
    #[error("device lost: {0}")]
    Lost(io::Error),
}

/// A byte link to a device.
pub trait Port: Send {
    /// Reads what has arrived, waiting at most `timeout`; `Ok(0)` means nothing came.
    fn read_some(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, PortError>;
    fn write_all(&mut self, data: &[u8]) -> Result<(), PortError>;
}

/// A serial device (or pseudo-terminal) opened raw, 8N1.
pub struct SerialLink {
    port: serialport::TTYPort,
}

impl SerialLink {
    /// Opens `path` exclusively. `baud` matters only for real UARTs; CDC-ACM and ptys ignore it.
    pub fn open(path: &Path, baud: u32) -> Result<Self, PortError> {
        let port = serialport::new(path.to_string_lossy(), baud)
            .timeout(Duration::from_millis(10))
            .open_native()
            .map_err(|reason| PortError::Open {
                path: path.to_owned(),
                reason,
            })?;
        Ok(Self { port })
    }
}

impl Port for SerialLink {
    fn read_some(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, PortError> {
        use serialport::SerialPort;
        self.port
            .set_timeout(timeout)
            .map_err(|e| PortError::Lost(e.into()))?;
        match self.port.read(buf) {
            // poll() said readable but there is nothing: the other end hung up.
            Ok(0) => Err(PortError::Lost(io::ErrorKind::UnexpectedEof.into())),
            Ok(n) => Ok(n),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut | io::ErrorKind::Interrupted
                ) =>
            {
                Ok(0)
            }
            Err(e) => Err(PortError::Lost(e)),
        }
    }

    fn write_all(&mut self, data: &[u8]) -> Result<(), PortError> {
        self.port.write_all(data).map_err(PortError::Lost)?;
        self.port.flush().map_err(PortError::Lost)
    }
}
