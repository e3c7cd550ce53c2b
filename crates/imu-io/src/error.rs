//! The crate's error type: every variant names the thing that failed and where.

use std::fmt;
use std::path::PathBuf;

/// Everything that can go wrong reading or writing a recording, a chain or a calibration file,
/// or opening a live source. Each variant carries the evidence: the file, the line (1-based) or
/// byte offset, and the column, key or field concerned.
#[derive(Debug)]
#[non_exhaustive]
pub enum Error {
    /// Opening, reading or writing a file failed at the operating-system level.
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done ("open", "read", "write", "create").
        action: &'static str,
        /// The underlying error.
        source: std::io::Error,
    },
    /// An imu-csv header is unusable (no `t` column, a duplicate or malformed column name).
    CsvHeader {
        /// The file.
        path: PathBuf,
        /// Line of the header (1-based, counting comment lines).
        line: u64,
        /// The offending column name (empty when the problem is a missing column).
        column: String,
        /// What is wrong.
        message: String,
    },
    /// An imu-csv data field is not a number (or `t` is not increasing).
    CsvField {
        /// The file.
        path: PathBuf,
        /// Line of the record (1-based).
        line: u64,
        /// Column name.
        column: String,
        /// The field as found.
        value: String,
        /// What is wrong.
        message: String,
    },
    /// An imu-csv record is malformed (wrong number of fields, not UTF-8, ...).
    CsvRecord {
        /// The file.
        path: PathBuf,
        /// Line of the record (1-based).
        line: u64,
        /// Byte offset of the record in the (decompressed) stream.
        byte_offset: u64,
        /// What is wrong.
        message: String,
    },
    /// Reading a recording failed part-way, after what came before was read (a gzip file that
    /// is truncated or corrupt, a device error).
    ReadAt {
        /// The file.
        path: PathBuf,
        /// The line being read (1-based; text formats): every line before it was read.
        line: Option<u64>,
        /// How far the (decompressed) content was read, in bytes, when known.
        byte_offset: Option<u64>,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A TOML file (chain, calibration) is malformed or has a wrong value.
    Toml {
        /// The file.
        path: PathBuf,
        /// Line (1-based), when known.
        line: Option<u64>,
        /// Dotted key, e.g. `joint[0].axis` (empty when the problem is not tied to a key).
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A chain names a sensor the recording does not have.
    MissingSensor {
        /// The chain file (or `<chain>` when given in memory).
        chain: PathBuf,
        /// The segment whose sensor is missing.
        segment: String,
        /// The sensor name the chain asks for.
        sensor: String,
        /// The sensors the recording has.
        available: Vec<String>,
    },
    /// An MCAP file is corrupt or not an MCAP file.
    Mcap {
        /// The file.
        path: PathBuf,
        /// Byte offset reached when the problem was detected (the problem is at or before it).
        byte_offset: u64,
        /// What is wrong (from the mcap library, or ours).
        message: String,
    },
    /// A candump log line is malformed.
    Candump {
        /// The file.
        path: PathBuf,
        /// Line (1-based).
        line: u64,
        /// What is wrong.
        message: String,
    },
    /// A serial port could not be opened or read.
    Port {
        /// The port path, e.g. `/dev/ttyUSB0`.
        port: String,
        /// Why: missing, busy, forbidden, or other.
        kind: PortErrorKind,
        /// The operating system's message.
        message: String,
    },
    /// A CAN interface could not be opened or read.
    Can {
        /// The interface name, e.g. `can0`.
        iface: String,
        /// The operating system's message.
        message: String,
    },
    /// A recording cannot be processed as asked (wrong format, nothing in it, ...).
    Input {
        /// The file or source.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The processing core refused the configuration (chain, calibration).
    Core {
        /// Where the configuration came from.
        origin: String,
        /// The core's message.
        message: String,
    },
}

/// Why a serial port could not be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum PortErrorKind {
    /// No such device.
    Missing,
    /// Another process holds the port.
    Busy,
    /// Permission denied (on Linux: join the `dialout` group).
    Forbidden,
    /// Any other failure.
    Other,
}

impl fmt::Display for PortErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Missing => "no such port",
            Self::Busy => "port is busy (another program has it open)",
            Self::Forbidden => "permission denied (on Linux, add yourself to the 'dialout' group)",
            Self::Other => "cannot open port",
        })
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io {
                path,
                action,
                source,
            } => {
                write!(f, "{}: cannot {action}: {source}", path.display())
            }
            Self::CsvHeader {
                path,
                line,
                column,
                message,
            } => {
                if column.is_empty() {
                    write!(f, "{}:{line}: bad header: {message}", path.display())
                } else {
                    write!(
                        f,
                        "{}:{line}: bad header column '{column}': {message}",
                        path.display()
                    )
                }
            }
            Self::CsvField {
                path,
                line,
                column,
                value,
                message,
            } => write!(
                f,
                "{}:{line}: column '{column}': value '{value}': {message}",
                path.display()
            ),
            Self::CsvRecord {
                path,
                line,
                byte_offset,
                message,
            } => write!(
                f,
                "{}:{line} (byte {byte_offset}): malformed record: {message}",
                path.display()
            ),
            Self::ReadAt {
                path,
                line,
                byte_offset,
                source,
            } => {
                write_place(f, path, *line)?;
                if let Some(b) = byte_offset {
                    write!(f, " (byte {b})")?;
                }
                write!(f, ": read failed: {source}")?;
                // flate2's words for a gzip stream that ends early or does not inflate.
                let msg = source.to_string();
                if msg.contains("deflate stream") || msg.contains("gzip") {
                    write!(
                        f,
                        " (the gzip file is truncated or corrupt; what came before was read)"
                    )?;
                }
                Ok(())
            }
            Self::Toml {
                path,
                line,
                key,
                message,
            } => {
                write_place(f, path, *line)?;
                if key.is_empty() {
                    write!(f, ": {message}")
                } else {
                    write!(f, ": key '{key}': {message}")
                }
            }
            Self::MissingSensor {
                chain,
                segment,
                sensor,
                available,
            } => write!(
                f,
                "{}: segment '{segment}' uses sensor '{sensor}', which the recording lacks \
                 (it has: {})",
                chain.display(),
                if available.is_empty() {
                    "none".to_string()
                } else {
                    available.join(", ")
                }
            ),
            Self::Mcap {
                path,
                byte_offset,
                message,
            } => {
                write!(
                    f,
                    "{}: corrupt MCAP near byte {byte_offset}: {message}",
                    path.display()
                )
            }
            Self::Candump {
                path,
                line,
                message,
            } => {
                write!(f, "{}:{line}: bad candump line: {message}", path.display())
            }
            Self::Port {
                port,
                kind,
                message,
            } => write!(f, "serial port {port}: {kind}: {message}"),
            Self::Can { iface, message } => write!(f, "CAN interface {iface}: {message}"),
            Self::Input { path, message } => write!(f, "{}: {message}", path.display()),
            Self::Core { origin, message } => write!(f, "{origin}: {message}"),
        }
    }
}

/// The OS error of [`Error::Io`] is part of the message (not returned by `source()`, so
/// error-chain printers do not repeat it).
impl std::error::Error for Error {}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Shorthand for an [`Error::Io`].
pub(crate) fn io_err(
    path: &std::path::Path,
    action: &'static str,
    source: std::io::Error,
) -> Error {
    Error::Io {
        path: path.to_path_buf(),
        action,
        source,
    }
}

/// `path` or `path:line`, the start of a message about a place in a file.
fn write_place(
    f: &mut std::fmt::Formatter<'_>,
    path: &std::path::Path,
    line: Option<u64>,
) -> std::fmt::Result {
    write!(f, "{}", path.display())?;
    match line {
        Some(line) => write!(f, ":{line}"),
        None => Ok(()),
    }
}
