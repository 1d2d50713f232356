//! Flight logs: one MCAP file per flight that Foxglove and PlotJuggler open without
//! configuration, and the review that turns it into numbers, plots and an HTML page.
//!
//! * [`FlightRecorder`] writes: JSON messages with JSON Schema (protobuf for the high-rate
//!   records, [`proto`]), zstd chunks, simulation-time stamps, a flush at least every second of
//!   wall time and of simulated time (a killed process leaves a readable file and loses at most
//!   a second of flight), summary and index on [`FlightRecorder::finish`].
//! * [`topics`] binds each topic name to its record type and rate; [`records`] holds our typed
//!   records (`autopilot.*` schemas), [`foxglove`] Foxglove's well-known ones (`foxglove.*`,
//!   published in an ENU world / FLU body, as Foxglove's 3D panel expects).
//! * [`review()`] reads a file (also a cut-off one) into a [`ReviewReport`]; [`write_plots`] and
//!   [`write_html`] draw it.
//!
//! * [`FlightLogger`] ([`flight`]) is what the node owns: one file per flight, fed each core
//!   step, and the ground-station events ([`LogEvent`]).
//! * [`command`] is `autopilot review FLIGHT.mcap [--plots DIR] [--html FILE] [--json]`.
//!
//! This module does I/O (files, and the wall clock for flushing) and sits beside the pure core:
//! the node owns a logger and feeds it what the core published each step.

pub mod command;
pub mod flight;
pub mod foxglove;
pub mod html;
pub mod mcap_writer;
pub mod plots;
pub mod proto;
pub mod recorder;
pub mod records;
pub mod review;
pub mod schema;
pub mod topics;

pub use flight::{
    default_log_dir, FlightLogConfig, FlightLogger, LogEvent, LoggedFlight, OpenFileWatch,
};
pub use html::write_html;
pub use plots::write_plots;
pub use recorder::{
    BatchedFusion, FlightMetadata, FlightRecorder, RecorderError, RecorderOptions, RecordingSummary,
};
pub use review::{load, review, FlightLog, ReportError, ReviewError, ReviewReport};
pub use schema::LogSchema;
pub use topics::Topic;
