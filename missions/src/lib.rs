//! Mission model, file formats and the bring-up scenarios.
//!
//! * [`item`]: the plan model: [`MissionItem`] (one variant per supported MAV_CMD),
//!   [`FenceItem`], [`RallyPoint`], and [`Plan`] holding the three lists of the MAVLink mission
//!   protocol (`mission_type` 0, 1, 2).
//! * [`wire`]: MISSION_ITEM_INT / MISSION_ITEM <-> the model ([`PlanItem`]), and a hand decoder
//!   of their payloads ([`RawMissionItem`]) so that unknown commands can be NACKed.
//! * [`error`]: typed errors naming list, item and field ([`ItemError`]), their MISSION_ACK
//!   results, and the value ranges of the per-item checks.
//! * [`mod@validate`]: the whole-list checks (DO_JUMP targets, fence polygons), capacity.
//! * [`fence`]: the geofence grouped into polygons and circles.
//! * [`plan`]: QGroundControl `.plan` JSON files; [`wpl`]: QGC WPL 110 text (`.waypoints`).
//! * [`scenario`]: setpoint scenarios used to bring a vehicle up without a ground station.
//! * [`world`]: obstacle worlds (seed 2's course map files), placed at home, NED.
//!
//! Nothing here reads a clock or a socket; [`load_plan_file`] is the one function that touches
//! the file system, for binaries and tests.

pub mod error;
pub mod fence;
pub mod item;
pub mod landmarks;
pub mod plan;
pub mod scenario;
pub mod validate;
pub mod wire;
pub mod world;
pub mod wpl;

pub use error::{ItemError, ItemErrorKind};
pub use fence::Geofence;
pub use item::{
    AltFrame, ChangeTo, FenceItem, FenceZone, ItemFrame, LatLon, MissionItem, MissionPosition,
    MissionType, PayloadCommand, Plan, PlanList, RallyPoint, SpeedType,
};
pub use validate::validate;
pub use wire::{ItemEncoding, ItemFields, PlanItem, RawMissionItem};

use std::path::{Path, PathBuf};

/// A plan file that could not be loaded; names the file.
#[derive(Debug, thiserror::Error)]
pub enum PlanFileLoadError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Plan {
        path: PathBuf,
        source: plan::PlanFileError,
    },
    #[error("{path}: {source}")]
    Waypoints {
        path: PathBuf,
        source: wpl::WplError,
    },
    #[error("{path}: unknown plan file type; expected .plan (QGC JSON) or .waypoints/.txt (QGC WPL 110)")]
    UnknownType { path: PathBuf },
}

/// Reads a `.plan` (QGC JSON) or `.waypoints` / `.txt` (QGC WPL 110) file into a validated
/// [`Plan`].
pub fn load_plan_file(path: &Path) -> Result<Plan, PlanFileLoadError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let read = || {
        std::fs::read_to_string(path).map_err(|source| PlanFileLoadError::Io {
            path: path.to_path_buf(),
            source,
        })
    };
    match ext.as_deref() {
        Some("plan") => plan::parse_plan(&read()?).map_err(|source| PlanFileLoadError::Plan {
            path: path.to_path_buf(),
            source,
        }),
        Some("waypoints" | "txt") => wpl::WaypointFile::parse(&read()?)
            .map(|f| f.to_plan())
            .map_err(|source| PlanFileLoadError::Waypoints {
                path: path.to_path_buf(),
                source,
            }),
        _ => Err(PlanFileLoadError::UnknownType {
            path: path.to_path_buf(),
        }),
    }
}
