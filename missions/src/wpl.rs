//! QGC WPL 110 text files (`.waypoints`; mavlink.io "File Formats", pymavlink `mavwp.py`).
//!
//! ```text
//! QGC WPL 110
//! <seq> <current> <frame> <command> <p1> <p2> <p3> <p4> <p5/lat> <p6/lon> <p7/alt> <autocontinue>
//! ```
//! Fields are tab-separated (any whitespace is read, as mavwp does); `#` lines and blank lines
//! are skipped. Numbers are written with Rust's shortest round-trip formatting, so
//! parse -> write -> parse is exact; NaN is written `NaN` (.NET and Python read it).
//!
//! Home: line `seq 0` is the home position in every tool that writes this format (Mission
//! Planner, MAVProxy, QGC's export). It is required, must be a NAV_WAYPOINT (16; Mission
//! Planner's command 0 is read as 16, as mavwp does) and becomes [`WaypointFile::home`]; the
//! mission is the lines after it. DO_JUMP param 1 in the file counts the home line (the first
//! mission item is 1); `MissionItem::DoJump::target_seq` is the index in the mission.
//!
//! Upload: MAVProxy's `wp load` sends every line, home included, as seq 0..N (mavwp renumbers
//! lines in file order), so an ArduPilot vehicle overwrites item 0 with its home while a
//! PX4-style vehicle gets a NAV_WAYPOINT at home's ground altitude as its first item.
//! [`WaypointFile::to_wire_items`] reproduces that upload exactly, including MAVProxy's
//! truncation of `lat * 1e7` in MISSION_ITEM_INT.

use link::geo::Geodetic;

use crate::error::ItemError;
use crate::item::{AltFrame, MissionItem, MissionPosition, Plan};
use crate::validate;
use crate::wire::{ItemEncoding, ItemFields, PlanItem, RawCoordinates, RawMissionItem};

/// The header line this module reads and writes.
pub const HEADER: &str = "QGC WPL 110";

const CMD_NAV_WAYPOINT: u16 = 16;
const CMD_DO_JUMP: u16 = 177;

/// A WPL file: the home line and the mission after it.
#[derive(Debug, Clone, PartialEq)]
pub struct WaypointFile {
    /// Line `seq 0`, usually AMSL (frame 0).
    pub home: MissionPosition,
    pub mission: Vec<MissionItem>,
}

/// Why a WPL file cannot be read or a plan cannot be written as one. Line numbers are 1-based
/// lines of the file (the header is line 1).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WplError {
    #[error("line 1: expected the header {HEADER:?}, found {0:?}")]
    Header(String),
    #[error("line {line}: expected 12 fields (seq current frame command p1..p7 autocontinue), found {found}")]
    FieldCount { line: usize, found: usize },
    #[error("line {line}: field {field} ({name}) {value:?} is not {expected}")]
    Field {
        line: usize,
        field: usize,
        name: &'static str,
        value: String,
        expected: &'static str,
    },
    #[error("line {line}: seq {found} where {expected} was expected (items must be numbered 0, 1, 2, ...)")]
    Sequence {
        line: usize,
        found: u64,
        expected: usize,
    },
    #[error("no items: a WPL file needs at least the home line (seq 0)")]
    NoHome,
    #[error("line {line}: seq 0 must be the home position (NAV_WAYPOINT, command 16), found command {command}")]
    HomeCommand { line: usize, command: u16 },
    #[error("line {line}: home position: {error}")]
    Home { line: usize, error: ItemError },
    #[error("line {line}: DO_JUMP targets seq 0, the home position, which is not a mission item")]
    JumpToHome { line: usize },
    #[error("line {line} (seq {seq}): {error}")]
    Item {
        line: usize,
        seq: usize,
        error: ItemError,
    },
    #[error("cannot write a WPL file: {0}")]
    Unrepresentable(&'static str),
}

const FIELD_NAMES: [&str; 12] = [
    "seq",
    "current",
    "frame",
    "command",
    "param1",
    "param2",
    "param3",
    "param4",
    "param5/latitude",
    "param6/longitude",
    "param7/altitude",
    "autocontinue",
];

struct Line<'a> {
    number: usize,
    fields: Vec<&'a str>,
}

impl Line<'_> {
    fn fault(&self, i: usize, expected: &'static str) -> WplError {
        WplError::Field {
            line: self.number,
            field: i + 1,
            name: FIELD_NAMES[i],
            value: self.fields[i].to_string(),
            expected,
        }
    }

    fn integer(&self, i: usize, max: u64) -> Result<u64, WplError> {
        self.fields[i]
            .parse::<u64>()
            .ok()
            .filter(|v| *v <= max)
            .ok_or_else(|| self.fault(i, "a whole number in range"))
    }

    fn number(&self, i: usize) -> Result<f64, WplError> {
        self.fields[i]
            .parse::<f64>()
            .map_err(|_| self.fault(i, "a number"))
    }

    fn item_fields(&self) -> Result<ItemFields, WplError> {
        let mut params = [0.0; 7];
        for (k, p) in params.iter_mut().enumerate() {
            *p = self.number(4 + k)?;
        }
        self.integer(1, 1)?;
        Ok(ItemFields {
            command: self.integer(3, u64::from(u16::MAX))? as u16,
            frame: self.integer(2, u64::from(u8::MAX))? as u8,
            params,
            autocontinue: self.integer(11, 1)? == 1,
        })
    }
}

impl WaypointFile {
    /// Reads and validates a QGC WPL 110 file.
    pub fn parse(text: &str) -> Result<Self, WplError> {
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim()));
        let header = lines.next().map(|(_, l)| l).unwrap_or_default();
        if header != HEADER {
            return Err(WplError::Header(header.to_string()));
        }
        let mut parsed = Vec::new();
        for (number, text) in lines {
            if text.is_empty() || text.starts_with('#') {
                continue;
            }
            let line = Line {
                number,
                fields: text.split_whitespace().collect(),
            };
            if line.fields.len() != 12 {
                return Err(WplError::FieldCount {
                    line: number,
                    found: line.fields.len(),
                });
            }
            let seq = line.integer(0, u64::from(u16::MAX))?;
            if seq != parsed.len() as u64 {
                return Err(WplError::Sequence {
                    line: number,
                    found: seq,
                    expected: parsed.len(),
                });
            }
            parsed.push((number, line.item_fields()?));
        }

        let (&(home_line, mut home_fields), items) =
            parsed.split_first().ok_or(WplError::NoHome)?;
        if home_fields.command == 0 {
            home_fields.command = CMD_NAV_WAYPOINT;
        }
        if home_fields.command != CMD_NAV_WAYPOINT {
            return Err(WplError::HomeCommand {
                line: home_line,
                command: home_fields.command,
            });
        }
        let home = match MissionItem::from_fields(0, &home_fields) {
            Ok(MissionItem::NavWaypoint { position, .. }) => position,
            Ok(_) => {
                return Err(WplError::HomeCommand {
                    line: home_line,
                    command: home_fields.command,
                })
            }
            Err(error) => {
                return Err(WplError::Home {
                    line: home_line,
                    error,
                })
            }
        };

        let mut mission = Vec::with_capacity(items.len());
        for (i, &(line, mut fields)) in items.iter().enumerate() {
            if fields.command == CMD_DO_JUMP {
                match fields.params[0] {
                    0.0 => return Err(WplError::JumpToHome { line }),
                    p if p >= 1.0 => fields.params[0] = p - 1.0,
                    _ => {}
                }
            }
            let seq = u16::try_from(i).unwrap_or(u16::MAX);
            let item = MissionItem::from_fields(seq, &fields).map_err(|error| WplError::Item {
                line,
                seq: i + 1,
                error,
            })?;
            mission.push(item);
        }
        validate::validate_mission(&mission).map_err(|error| {
            let i = usize::from(error.seq);
            WplError::Item {
                line: items[i].0,
                seq: i + 1,
                error,
            }
        })?;
        Ok(Self { home, mission })
    }

    /// The file's lines as (current, fields), home first, DO_JUMP targets in file numbering.
    fn lines(&self) -> Vec<(u8, ItemFields)> {
        let home = MissionItem::NavWaypoint {
            position: self.home,
            hold_s: 0.0,
            acceptance_radius_m: None,
            pass_radius_m: 0.0,
            yaw_deg: Some(0.0),
        };
        let mut lines = vec![(1, home.to_fields())];
        lines.extend(self.mission.iter().map(|item| {
            let mut fields = item.to_fields();
            if let MissionItem::DoJump { target_seq, .. } = item {
                fields.params[0] = f64::from(*target_seq) + 1.0;
            }
            (0, fields)
        }));
        lines
    }

    /// The file text (validated first).
    pub fn to_text(&self) -> Result<String, WplError> {
        validate::validate_mission(&self.mission).map_err(|error| WplError::Item {
            line: usize::from(error.seq) + 3,
            seq: usize::from(error.seq) + 1,
            error,
        })?;
        let mut out = String::from(HEADER);
        out.push('\n');
        for (seq, (current, f)) in self.lines().into_iter().enumerate() {
            let p = f.params;
            out.push_str(&format!(
                "{seq}\t{current}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\n",
                f.frame,
                f.command,
                p[0],
                p[1],
                p[2],
                p[3],
                p[4],
                p[5],
                p[6],
                u8::from(f.autocontinue)
            ));
        }
        Ok(out)
    }

    /// The items MAVProxy (`wp load` with pymavlink's `mavwp`) uploads for the file
    /// [`Self::to_text`] writes: every line including home, seq = line order, `current` and
    /// `autocontinue` as in the file. In MISSION_ITEM_INT, `x`/`y` are `int(lat * 1e7)` (Python
    /// truncation) for commands that have a location and `int(x)` otherwise, and the frame is
    /// the file's (0/3/10, not the `_INT` variants); in MISSION_ITEM they are `f32`.
    pub fn to_wire_items(
        &self,
        target_system: u8,
        target_component: u8,
        encoding: ItemEncoding,
    ) -> Vec<RawMissionItem> {
        self.lines()
            .into_iter()
            .enumerate()
            .map(|(seq, (current, f))| {
                let p = f.params;
                let xy = match encoding {
                    ItemEncoding::Float => RawCoordinates::Float {
                        x: p[4] as f32,
                        y: p[5] as f32,
                    },
                    ItemEncoding::Int => {
                        let scale = if has_location(f.command) { 1e7 } else { 1.0 };
                        RawCoordinates::Int {
                            x: (p[4] * scale) as i32,
                            y: (p[5] * scale) as i32,
                        }
                    }
                };
                RawMissionItem {
                    target_system,
                    target_component,
                    seq: u16::try_from(seq).unwrap_or(u16::MAX),
                    frame: f.frame,
                    command: f.command,
                    current,
                    autocontinue: u8::from(f.autocontinue),
                    param1: p[0] as f32,
                    param2: p[1] as f32,
                    param3: p[2] as f32,
                    param4: p[3] as f32,
                    xy,
                    z: p[6] as f32,
                    mission_type: 0,
                }
            })
            .collect()
    }

    /// The plan: the mission, with the home as planned home when it is AMSL.
    pub fn to_plan(&self) -> Plan {
        let planned_home = (self.home.alt_frame == AltFrame::Amsl).then_some(Geodetic {
            lat_deg: self.home.lat_deg,
            lon_deg: self.home.lon_deg,
            alt_amsl_m: self.home.alt_m,
        });
        Plan {
            planned_home,
            mission: self.mission.clone(),
            ..Plan::default()
        }
    }

    /// A WPL file for a plan; refused if it has a fence or rally points (the format has no
    /// place for them) or no planned home.
    pub fn from_plan(plan: &Plan) -> Result<Self, WplError> {
        if !plan.fence.is_empty() || !plan.rally.is_empty() {
            return Err(WplError::Unrepresentable(
                "QGC WPL holds only the mission; use a .plan file for fence and rally points",
            ));
        }
        let home = plan.planned_home.ok_or(WplError::Unrepresentable(
            "the plan has no planned home position for line 0",
        ))?;
        Ok(Self {
            home: MissionPosition::amsl(home.lat_deg, home.lon_deg, home.alt_amsl_m),
            mission: plan.mission.clone(),
        })
    }
}

/// Commands whose params 5/6 are a location (`hasLocation` in MAVLink's common.xml), which
/// MAVProxy scales by 1e7 in MISSION_ITEM_INT.
fn has_location(command: u16) -> bool {
    matches!(
        command,
        16 | 17 | 18 | 19 | 21 | 22 | 31 | 179 | 189 | 195 | 201 | 5000..=5004 | 5100
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::item::{ChangeTo, SpeedType};
    use link::mavlink::MavlinkVersion;

    const MISSION_PLANNER: &str = "QGC WPL 110\r\n\
        0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488\t1\r\n\
        1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t10\t1\r\n\
        2\t0\t3\t16\t0\t0\t0\t0\t47.3978\t8.5457\t10\t1\r\n\
        3\t0\t3\t178\t1\t5\t-1\t0\t0\t0\t0\t1\r\n\
        4\t0\t3\t16\t2\t0\t0\tNaN\t47.3979\t8.5458\t12.5\t1\r\n\
        5\t0\t0\t177\t2\t1\t0\t0\t0\t0\t0\t1\r\n\
        6\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0\t1\r\n";

    #[test]
    fn reads_a_mission_planner_file_with_home_and_file_numbered_jumps() {
        let f = WaypointFile::parse(MISSION_PLANNER).unwrap();
        assert_eq!(f.home, MissionPosition::amsl(47.397742, 8.545594, 488.0));
        assert_eq!(f.mission.len(), 6);
        assert_eq!(
            f.mission[0],
            MissionItem::NavTakeoff {
                lat_lon: None,
                alt_m: 10.0,
                alt_frame: AltFrame::RelativeHome,
                yaw_deg: Some(0.0),
            }
        );
        assert_eq!(
            f.mission[2],
            MissionItem::DoChangeSpeed {
                speed_type: SpeedType::Groundspeed,
                speed_mps: ChangeTo::Value(5.0),
                throttle_pct: ChangeTo::NoChange,
            }
        );
        // File seq 2 is mission index 1.
        assert_eq!(
            f.mission[4],
            MissionItem::DoJump {
                target_seq: 1,
                repeat: 1
            }
        );
        assert_eq!(f.to_plan().planned_home, Some(Geodetic::DEFAULT_HOME));
    }

    #[test]
    fn write_then_parse_is_exact() {
        let f = WaypointFile::parse(MISSION_PLANNER).unwrap();
        let text = f.to_text().unwrap();
        assert_eq!(WaypointFile::parse(&text).unwrap(), f);
        assert!(text.starts_with("QGC WPL 110\n0\t1\t0\t16\t"), "{text}");
        assert!(text.contains("\n5\t0\t2\t177\t2\t1\t"), "{text}");
        let from_plan = WaypointFile::from_plan(&f.to_plan()).unwrap();
        assert_eq!(from_plan, f);
    }

    #[test]
    fn awkward_decimals_survive() {
        let mut f = WaypointFile::parse(MISSION_PLANNER).unwrap();
        f.mission.push(MissionItem::NavWaypoint {
            position: MissionPosition::relative_home(47.397_742_123_456_78, -0.1 - 0.2, 1.0 / 3.0),
            hold_s: 1e-9,
            acceptance_radius_m: Some(0.1 + 0.2),
            pass_radius_m: 0.0,
            yaw_deg: Some(-0.0),
        });
        let back = WaypointFile::parse(&f.to_text().unwrap()).unwrap();
        assert_eq!(back, f);
    }

    #[test]
    fn errors_name_the_line_and_field() {
        let e = WaypointFile::parse("QGC WPL 100\n").unwrap_err();
        assert_eq!(e, WplError::Header("QGC WPL 100".into()));
        let bad_number = MISSION_PLANNER.replace("47.3978\t", "47.39x\t");
        assert_eq!(
            WaypointFile::parse(&bad_number).unwrap_err().to_string(),
            "line 4: field 9 (param5/latitude) \"47.39x\" is not a number"
        );
        let bad_lat = MISSION_PLANNER.replace("47.3978\t", "97.3978\t");
        let e = WaypointFile::parse(&bad_lat).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("line 4 (seq 2): mission item 1: param5 (latitude, deg) 97.3978"),
            "{e}"
        );
        let short = MISSION_PLANNER.replace("6\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0\t1", "6\t0\t3\t20");
        assert_eq!(
            WaypointFile::parse(&short).unwrap_err(),
            WplError::FieldCount { line: 8, found: 4 }
        );
        let gap = MISSION_PLANNER.replace("\n3\t0\t3\t178", "\n7\t0\t3\t178");
        assert!(matches!(
            WaypointFile::parse(&gap).unwrap_err(),
            WplError::Sequence {
                line: 5,
                found: 7,
                expected: 3
            }
        ));
        let unknown = MISSION_PLANNER.replace("\t20\t", "\t31000\t");
        let e = WaypointFile::parse(&unknown).unwrap_err();
        assert!(
            e.to_string().contains("command 31000 is not supported"),
            "{e}"
        );
        let jump_far = MISSION_PLANNER.replace("\t177\t2\t", "\t177\t40\t");
        let e = WaypointFile::parse(&jump_far).unwrap_err();
        assert!(
            matches!(
                e,
                WplError::Item {
                    line: 7,
                    seq: 5,
                    ..
                }
            ),
            "{e}"
        );
        let jump_home = MISSION_PLANNER.replace("\t177\t2\t", "\t177\t0\t");
        assert_eq!(
            WaypointFile::parse(&jump_home).unwrap_err(),
            WplError::JumpToHome { line: 7 }
        );
        assert_eq!(WaypointFile::parse("QGC WPL 110\n"), Err(WplError::NoHome));
    }

    #[test]
    fn mission_planner_home_command_zero_reads_as_a_waypoint() {
        let mp = MISSION_PLANNER.replace("0\t1\t0\t16\t", "0\t1\t0\t0\t");
        assert_eq!(
            WaypointFile::parse(&mp).unwrap(),
            WaypointFile::parse(MISSION_PLANNER).unwrap()
        );
        let takeoff_first = MISSION_PLANNER.replace("0\t1\t0\t16\t", "0\t1\t0\t22\t");
        assert!(matches!(
            WaypointFile::parse(&takeoff_first),
            Err(WplError::HomeCommand {
                line: 2,
                command: 22
            })
        ));
    }

    #[test]
    fn wire_items_are_what_mavproxy_uploads() {
        let f = WaypointFile::parse(MISSION_PLANNER).unwrap();
        let items = f.to_wire_items(1, 1, ItemEncoding::Int);
        assert_eq!(items.len(), 7);
        assert_eq!(
            (items[0].seq, items[0].current, items[0].command),
            (0, 1, 16)
        );
        // Python: int(47.3978 * 1.0e7) == 473977999 (the product is 473977999.99999994).
        assert_eq!(
            items[2].xy,
            RawCoordinates::Int {
                x: 473_977_999,
                y: 85_457_000
            }
        );
        assert_eq!(items[2].frame, 3);
        // A DO_JUMP keeps the file's numbering, which counts the home line.
        assert_eq!((items[5].command, items[5].param1), (177, 2.0));
        // The vehicle reads every line after home as the file's mission item.
        for (i, raw) in items[1..].iter().enumerate() {
            let item = MissionItem::from_raw(raw).unwrap();
            if let MissionItem::DoJump { .. } = item {
                continue;
            }
            let expected = &f.mission[i];
            match (&item, expected) {
                (
                    MissionItem::NavWaypoint { position: a, .. },
                    MissionItem::NavWaypoint { position: b, .. },
                ) => {
                    assert!((a.lat_deg - b.lat_deg).abs() <= 1e-7);
                    assert!((a.lon_deg - b.lon_deg).abs() <= 1e-7);
                }
                _ => assert_eq!(&item, expected),
            }
        }
        let float = f.to_wire_items(1, 1, ItemEncoding::Float);
        assert_eq!(
            float[2].xy,
            RawCoordinates::Float {
                x: 47.3978_f32,
                y: 8.5457_f32
            }
        );
        // mission_type 0 is the zero tail MAVLink 2 drops.
        assert_eq!(float[2].to_payload(MavlinkVersion::V2).len(), 37);
    }

    #[test]
    fn plans_with_fence_or_rally_do_not_fit() {
        let mut plan = WaypointFile::parse(MISSION_PLANNER).unwrap().to_plan();
        plan.rally.push(crate::item::RallyPoint {
            position: MissionPosition::relative_home(47.0, 8.0, 10.0),
        });
        assert!(matches!(
            WaypointFile::from_plan(&plan),
            Err(WplError::Unrepresentable(_))
        ));
    }
}
