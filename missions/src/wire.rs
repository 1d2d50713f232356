//! MAVLink mission items <-> the plan model.
//!
//! Three representations, from the wire inwards:
//! * [`RawMissionItem`]: MISSION_ITEM_INT (id 73) or MISSION_ITEM (id 39) field for field,
//!   with `command` and `frame` as plain integers. [`RawMissionItem::from_payload`] decodes it
//!   by hand from a frame's payload, because rust-mavlink rejects a whole message whose `command`
//!   is not in its MAV_CMD enum, and such an item must be answered MAV_MISSION_UNSUPPORTED
//!   rather than dropped.
//! * [`ItemFields`]: what every format shares (command, frame, params 1-7 as `f64`). Files
//!   carry exactly this; params 5/6 are degrees for global frames.
//! * the typed items ([`MissionItem`], [`FenceItem`], [`RallyPoint`]), via [`PlanItem`].
//!
//! Wire rules (MAVLink mission protocol; MAVSDK, QGC, PX4 and MAVProxy sources):
//! * MISSION_ITEM_INT `x`/`y` are `degE7` in global frames, plain integers in MAV_FRAME_MISSION
//!   and `m * 1e4` in local frames; INT32_MAX there, and NaN in float params, mean "unset".
//!   MISSION_ITEM carries params 5/6 as `f32` degrees (about 1 m resolution at 47 deg).
//! * Accepted frames for positional items: 0/5 (AMSL), 3/6 (above home), 10/11 (above terrain).
//!   Non-positional items may come in any frame (ArduPilot tools send DO items in frame 0 or 3);
//!   they are sent in MAV_FRAME_MISSION (2).
//! * Sent positions use the `_INT` frames in MISSION_ITEM_INT (6 for above home: MAVSDK's
//!   `download_mission` fails on 0, 3 and 5) and the plain ones (0/3/10) in MISSION_ITEM and
//!   files, which is what pymavlink and MAVProxy expect.
//! * Absent take-off/land latitude and longitude are sent as 0/0 (ArduPilot's "here"); 0/0,
//!   NaN/NaN and INT32_MAX/INT32_MAX are read as absent.
//! * Wire layout (MAVLink serialization: fields sorted by type size, little-endian): param1-4
//!   f32, x, y (i32 or f32), z f32, seq u16, command u16, target_system, target_component,
//!   frame, current, autocontinue u8, then the extension `mission_type` u8: 37 + 1 bytes.
//!   MAVLink 2 truncates trailing zero bytes (at least one byte is kept); a MAVLink 1 payload is
//!   the 37 base bytes, so its mission_type reads as 0, the mission.

// The deprecated names are the wire: MAVSDK needs MAV_FRAME_GLOBAL_RELATIVE_ALT_INT and
// pymavlink scripts send MISSION_ITEM.
#![allow(deprecated)]

use link::common::{MavFrame, MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA};
use link::mavlink::{MavlinkVersion, Message};
use link::MavMessage;

use crate::error::{
    ItemError, ItemErrorKind, ParamFault, ALT_AMSL_RANGE_M, ALT_RELATIVE_RANGE_M, LAT_RANGE_DEG,
    LON_RANGE_DEG,
};
use crate::item::{
    AltFrame, ChangeTo, FenceItem, FenceZone, ItemFrame, LatLon, MissionItem, MissionPosition,
    MissionType, PayloadCommand, Plan, PlanList, RallyPoint, SpeedType,
};

/// Message id of MISSION_ITEM (float coordinates, deprecated but sent by pymavlink scripts).
pub const MISSION_ITEM_ID: u32 = 39;
/// Message id of MISSION_ITEM_INT.
pub const MISSION_ITEM_INT_ID: u32 = 73;
/// Payload length without the `mission_type` extension (the MAVLink 1 length).
pub const MISSION_ITEM_BASE_LEN: usize = 37;
/// Payload length with the extension.
pub const MISSION_ITEM_FULL_LEN: usize = 38;

const NAN: f64 = f64::NAN;

/// Which message carries an item.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ItemEncoding {
    /// MISSION_ITEM_INT: `x`/`y` as integers.
    Int,
    /// MISSION_ITEM: `x`/`y` as `f32`.
    Float,
}

/// The fields every representation shares.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ItemFields {
    /// MAV_CMD id.
    pub command: u16,
    /// MAV_FRAME id.
    pub frame: u8,
    /// param1..param7. NaN = unset. 5/6 are degrees in global frames.
    pub params: [f64; 7],
    /// Read, not modelled: every item continues (see [`crate::item`]).
    pub autocontinue: bool,
}

/// The plan item a MAV_FRAME id describes; `None` for local and unknown frames.
pub fn item_frame(frame: u8) -> Option<ItemFrame> {
    use MavFrame::*;
    let global = |f| Some(ItemFrame::Global(f));
    match frame {
        f if f == MAV_FRAME_MISSION as u8 => Some(ItemFrame::Mission),
        f if f == MAV_FRAME_GLOBAL as u8 || f == MAV_FRAME_GLOBAL_INT as u8 => {
            global(AltFrame::Amsl)
        }
        f if f == MAV_FRAME_GLOBAL_RELATIVE_ALT as u8
            || f == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT as u8 =>
        {
            global(AltFrame::RelativeHome)
        }
        f if f == MAV_FRAME_GLOBAL_TERRAIN_ALT as u8
            || f == MAV_FRAME_GLOBAL_TERRAIN_ALT_INT as u8 =>
        {
            global(AltFrame::Terrain)
        }
        _ => None,
    }
}

/// Reads the params of one item and refuses values the command cannot take; each refusal
/// names the param and what it means for this command.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ParamCheck<'a> {
    kind: MissionType,
    seq: u16,
    fields: &'a ItemFields,
}

impl<'a> ParamCheck<'a> {
    pub(crate) fn new(kind: MissionType, seq: u16, fields: &'a ItemFields) -> Self {
        Self { kind, seq, fields }
    }

    pub(crate) fn error(&self, kind: ItemErrorKind) -> ItemError {
        ItemError::new(self.kind, self.seq, kind)
    }

    fn fault(&self, param: u8, field: &'static str, fault: ParamFault) -> ItemError {
        self.error(ItemErrorKind::InvalidParam {
            param,
            field,
            fault,
        })
    }

    pub(crate) fn unsupported_command(&self) -> ItemError {
        self.error(ItemErrorKind::UnsupportedCommand {
            command: self.fields.command,
        })
    }

    fn raw(&self, param: u8) -> f64 {
        self.fields.params[usize::from(param - 1)]
    }

    fn check_range(
        &self,
        param: u8,
        field: &'static str,
        value: f64,
        (min, max): (f64, f64),
    ) -> Result<f64, ItemError> {
        if (min..=max).contains(&value) {
            Ok(value)
        } else {
            Err(self.fault(param, field, ParamFault::OutOfRange { value, min, max }))
        }
    }

    /// A value that must be given.
    pub(crate) fn required(
        &self,
        param: u8,
        field: &'static str,
        range: (f64, f64),
    ) -> Result<f64, ItemError> {
        let v = self.raw(param);
        if v.is_nan() {
            return Err(self.fault(param, field, ParamFault::Missing));
        }
        self.check_range(param, field, v, range)
    }

    /// A value that may be NaN (unset).
    pub(crate) fn optional(
        &self,
        param: u8,
        field: &'static str,
        range: (f64, f64),
    ) -> Result<Option<f64>, ItemError> {
        let v = self.raw(param);
        if v.is_nan() {
            return Ok(None);
        }
        self.check_range(param, field, v, range).map(Some)
    }

    /// A whole number that must be given (MAVLink sends counts and indices as floats).
    pub(crate) fn whole(
        &self,
        param: u8,
        field: &'static str,
        range: (f64, f64),
    ) -> Result<i64, ItemError> {
        let v = self.required(param, field, range)?;
        if v.fract() != 0.0 {
            return Err(self.fault(param, field, ParamFault::NotWhole(v)));
        }
        Ok(v as i64)
    }

    /// A whole number where NaN means `default`.
    pub(crate) fn whole_or(
        &self,
        param: u8,
        field: &'static str,
        range: (f64, f64),
        default: i64,
    ) -> Result<i64, ItemError> {
        if self.raw(param).is_nan() {
            Ok(default)
        } else {
            self.whole(param, field, range)
        }
    }

    /// MAV_BOOL: exactly 0 or 1.
    pub(crate) fn flag(&self, param: u8, field: &'static str) -> Result<bool, ItemError> {
        let v = self.raw(param);
        match v {
            0.0 => Ok(false),
            1.0 => Ok(true),
            _ => Err(self.fault(
                param,
                field,
                ParamFault::NotOneOf {
                    value: v,
                    allowed: "0, 1",
                },
            )),
        }
    }

    /// A heading in degrees; NaN = keep the vehicle's yaw mode.
    pub(crate) fn yaw(&self, param: u8) -> Result<Option<f64>, ItemError> {
        self.optional(param, "yaw, deg", (-360.0, 360.0))
    }

    pub(crate) fn refuse(&self, param: u8, field: &'static str, why: &'static str) -> ItemError {
        self.fault(param, field, ParamFault::Unsupported(why))
    }

    pub(crate) fn vertex_run(&self, declared: u16, found: usize) -> ItemError {
        self.fault(1, "vertex count", ParamFault::VertexRun { declared, found })
    }

    /// The altitude reference of a positional item (MAV_MISSION_UNSUPPORTED_FRAME otherwise).
    pub(crate) fn alt_frame(&self) -> Result<AltFrame, ItemError> {
        match item_frame(self.fields.frame) {
            Some(ItemFrame::Global(f)) => Ok(f),
            _ => Err(self.error(ItemErrorKind::UnsupportedFrame {
                command: self.fields.command,
                frame: self.fields.frame,
            })),
        }
    }

    /// Latitude (p5) and longitude (p6), both required.
    pub(crate) fn lat_lon(&self) -> Result<LatLon, ItemError> {
        Ok(LatLon {
            lat_deg: self.required(5, "latitude, deg", LAT_RANGE_DEG)?,
            lon_deg: self.required(6, "longitude, deg", LON_RANGE_DEG)?,
        })
    }

    /// Latitude and longitude where both 0 or both NaN mean "where the vehicle is".
    pub(crate) fn lat_lon_or_here(&self) -> Result<Option<LatLon>, ItemError> {
        let (lat, lon) = (self.raw(5), self.raw(6));
        if (lat == 0.0 && lon == 0.0) || (lat.is_nan() && lon.is_nan()) {
            return Ok(None);
        }
        self.lat_lon().map(Some)
    }

    /// Altitude (p7) in `frame`, required.
    pub(crate) fn alt(&self, frame: AltFrame) -> Result<f64, ItemError> {
        let range = match frame {
            AltFrame::Amsl => ALT_AMSL_RANGE_M,
            AltFrame::RelativeHome | AltFrame::Terrain => ALT_RELATIVE_RANGE_M,
        };
        self.required(7, "altitude, m", range)
    }

    /// A full position: global frame, latitude, longitude and altitude.
    pub(crate) fn position(&self) -> Result<MissionPosition, ItemError> {
        let alt_frame = self.alt_frame()?;
        let ll = self.lat_lon()?;
        Ok(MissionPosition {
            lat_deg: ll.lat_deg,
            lon_deg: ll.lon_deg,
            alt_m: self.alt(alt_frame)?,
            alt_frame,
        })
    }
}

impl ItemFrame {
    /// The MAV_FRAME sent for this frame in `encoding` (files use [`ItemEncoding::Float`]).
    pub fn mav_frame(self, encoding: ItemEncoding) -> MavFrame {
        use MavFrame::*;
        match (self, encoding) {
            (ItemFrame::Mission, _) => MAV_FRAME_MISSION,
            (ItemFrame::Global(AltFrame::Amsl), ItemEncoding::Int) => MAV_FRAME_GLOBAL_INT,
            (ItemFrame::Global(AltFrame::Amsl), ItemEncoding::Float) => MAV_FRAME_GLOBAL,
            (ItemFrame::Global(AltFrame::RelativeHome), ItemEncoding::Int) => {
                MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            }
            (ItemFrame::Global(AltFrame::RelativeHome), ItemEncoding::Float) => {
                MAV_FRAME_GLOBAL_RELATIVE_ALT
            }
            (ItemFrame::Global(AltFrame::Terrain), ItemEncoding::Int) => {
                MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
            }
            (ItemFrame::Global(AltFrame::Terrain), ItemEncoding::Float) => {
                MAV_FRAME_GLOBAL_TERRAIN_ALT
            }
        }
    }
}

/// Scale of MISSION_ITEM_INT `x`/`y` in `frame`: value = integer / scale.
fn int_xy_scale(frame: u8) -> f64 {
    match item_frame(frame) {
        Some(ItemFrame::Global(_)) => 1e7,
        Some(ItemFrame::Mission) => 1.0,
        None => 1e4,
    }
}

fn int_to_param(v: i32, scale: f64) -> f64 {
    if v == i32::MAX {
        NAN
    } else {
        f64::from(v) / scale
    }
}

fn param_to_int(v: f64, scale: f64) -> i32 {
    if v.is_nan() {
        i32::MAX
    } else {
        // `as` saturates out-of-range values; validation has refused them before sending.
        (v * scale).round() as i32
    }
}

/// A list item that converts to and from the wire. Implemented by [`MissionItem`],
/// [`FenceItem`] and [`RallyPoint`].
pub trait PlanItem: Sized {
    /// The list this kind of item belongs to.
    const MISSION_TYPE: MissionType;

    /// Converts and checks one item; `seq` is its index, for the error.
    fn from_fields(seq: u16, fields: &ItemFields) -> Result<Self, ItemError>;

    /// The MAV_CMD it is sent as.
    fn command(&self) -> link::common::MavCmd;

    fn item_frame(&self) -> ItemFrame;

    /// param1..param7 as sent; NaN = unset; 5/6 in degrees for global frames.
    fn params(&self) -> [f64; 7];

    /// The shared fields, frames as in files (0/2/3/10), autocontinue set.
    fn to_fields(&self) -> ItemFields {
        ItemFields {
            command: self.command() as u16,
            frame: self.item_frame().mav_frame(ItemEncoding::Float) as u8,
            params: self.params(),
            autocontinue: true,
        }
    }

    /// The MISSION_ITEM_INT to send (download, or MAVSDK/QGC clients).
    fn to_mission_item_int(
        &self,
        seq: u16,
        target_system: u8,
        target_component: u8,
    ) -> MISSION_ITEM_INT_DATA {
        let p = self.params();
        let frame = self.item_frame().mav_frame(ItemEncoding::Int);
        let scale = int_xy_scale(frame as u8);
        MISSION_ITEM_INT_DATA {
            param1: p[0] as f32,
            param2: p[1] as f32,
            param3: p[2] as f32,
            param4: p[3] as f32,
            x: param_to_int(p[4], scale),
            y: param_to_int(p[5], scale),
            z: p[6] as f32,
            seq,
            command: self.command(),
            target_system,
            target_component,
            frame,
            current: 0,
            autocontinue: 1,
            mission_type: Self::MISSION_TYPE.to_mav(),
        }
    }

    /// The float MISSION_ITEM to send (pymavlink clients that asked with MISSION_REQUEST).
    fn to_mission_item(
        &self,
        seq: u16,
        target_system: u8,
        target_component: u8,
    ) -> MISSION_ITEM_DATA {
        let p = self.params();
        MISSION_ITEM_DATA {
            param1: p[0] as f32,
            param2: p[1] as f32,
            param3: p[2] as f32,
            param4: p[3] as f32,
            x: p[4] as f32,
            y: p[5] as f32,
            z: p[6] as f32,
            seq,
            command: self.command(),
            target_system,
            target_component,
            frame: self.item_frame().mav_frame(ItemEncoding::Float),
            current: 0,
            autocontinue: 1,
            mission_type: Self::MISSION_TYPE.to_mav(),
        }
    }

    /// Converts a received item (its `mission_type` is the caller's to check).
    fn from_raw(raw: &RawMissionItem) -> Result<Self, ItemError> {
        Self::from_fields(raw.seq, &raw.fields())
    }

    fn from_mission_item_int(m: &MISSION_ITEM_INT_DATA) -> Result<Self, ItemError> {
        Self::from_raw(&RawMissionItem::from(m))
    }

    fn from_mission_item(m: &MISSION_ITEM_DATA) -> Result<Self, ItemError> {
        Self::from_raw(&RawMissionItem::from(m))
    }
}

fn opt(v: Option<f64>) -> f64 {
    v.unwrap_or(NAN)
}

fn change_to_param(c: ChangeTo) -> f64 {
    match c {
        ChangeTo::NoChange => -1.0,
        ChangeTo::VehicleDefault => -2.0,
        ChangeTo::Value(v) => v,
    }
}

fn speed_type_param(t: SpeedType) -> f64 {
    match t {
        SpeedType::Airspeed => 0.0,
        SpeedType::Groundspeed => 1.0,
        SpeedType::Climb => 2.0,
        SpeedType::Descent => 3.0,
    }
}

/// Upper bounds for values that have no natural one; beyond them a value is a typo.
const MAX_DURATION_S: f64 = 86_400.0;
const MAX_RADIUS_M: f64 = 100_000.0;
const MAX_SPEED_MPS: f64 = 100.0;

impl PlanItem for MissionItem {
    const MISSION_TYPE: MissionType = MissionType::Mission;

    fn from_fields(seq: u16, f: &ItemFields) -> Result<Self, ItemError> {
        let c = ParamCheck::new(MissionType::Mission, seq, f);
        let signed_radius = (-MAX_RADIUS_M, MAX_RADIUS_M);
        Ok(match f.command {
            16 => MissionItem::NavWaypoint {
                position: c.position()?,
                hold_s: c
                    .optional(1, "hold time, s", (0.0, MAX_DURATION_S))?
                    .unwrap_or(0.0),
                acceptance_radius_m: c
                    .optional(2, "acceptance radius, m", (0.0, MAX_RADIUS_M))?
                    .filter(|r| *r > 0.0),
                pass_radius_m: c
                    .optional(3, "pass radius, m", signed_radius)?
                    .unwrap_or(0.0),
                yaw_deg: c.yaw(4)?,
            },
            17 => MissionItem::NavLoiterUnlim {
                position: c.position()?,
                radius_m: c
                    .optional(3, "loiter radius, m", signed_radius)?
                    .unwrap_or(0.0),
                yaw_deg: c.yaw(4)?,
            },
            19 => MissionItem::NavLoiterTime {
                position: c.position()?,
                time_s: c.required(1, "loiter time, s", (0.0, MAX_DURATION_S))?,
                radius_m: c
                    .optional(3, "loiter radius, m", signed_radius)?
                    .unwrap_or(0.0),
            },
            20 => MissionItem::NavReturnToLaunch,
            21 => {
                let alt_frame = c.alt_frame()?;
                MissionItem::NavLand {
                    lat_lon: c.lat_lon_or_here()?,
                    alt_m: c.alt(alt_frame)?,
                    alt_frame,
                    abort_alt_m: c
                        .optional(1, "abort altitude, m", ALT_RELATIVE_RANGE_M)?
                        .filter(|a| *a != 0.0),
                    yaw_deg: c.yaw(4)?,
                }
            }
            22 => {
                let alt_frame = c.alt_frame()?;
                MissionItem::NavTakeoff {
                    lat_lon: c.lat_lon_or_here()?,
                    alt_m: c.alt(alt_frame)?,
                    alt_frame,
                    yaw_deg: c.yaw(4)?,
                }
            }
            93 => {
                let seconds = c.required(1, "delay, s", (-1.0, MAX_DURATION_S))?;
                if seconds < 0.0 {
                    return Err(c.refuse(
                        1,
                        "delay, s",
                        "time-of-day delays (param1 = -1) are not supported",
                    ));
                }
                MissionItem::NavDelay { seconds }
            }
            177 => MissionItem::DoJump {
                target_seq: c.whole(1, "jump target sequence number", (0.0, 65_535.0))? as u16,
                repeat: c.whole(2, "repeat count", (-1.0, 1e9))? as i32,
            },
            178 => {
                let speed_type = match c.whole_or(1, "speed type", (0.0, 3.0), 1)? {
                    0 => SpeedType::Airspeed,
                    1 => SpeedType::Groundspeed,
                    2 => SpeedType::Climb,
                    _ => SpeedType::Descent,
                };
                let change = |param, field, max| -> Result<ChangeTo, ItemError> {
                    Ok(match c.optional(param, field, (-2.0, max))? {
                        None => ChangeTo::NoChange,
                        Some(-1.0) => ChangeTo::NoChange,
                        Some(-2.0) => ChangeTo::VehicleDefault,
                        Some(v) if v >= 0.0 => ChangeTo::Value(v),
                        Some(_) => {
                            return Err(c.refuse(
                                param,
                                field,
                                "negative values other than -1 (no change) and -2 (default) are invalid",
                            ))
                        }
                    })
                };
                MissionItem::DoChangeSpeed {
                    speed_type,
                    speed_mps: change(2, "speed, m/s", MAX_SPEED_MPS)?,
                    throttle_pct: change(3, "throttle, %", 100.0)?,
                }
            }
            179 => MissionItem::DoSetHome {
                position: if c.flag(1, "use current position")? {
                    None
                } else {
                    Some(c.position()?)
                },
            },
            id => match PayloadCommand::from_id(id) {
                Some(command) => {
                    let frame = item_frame(f.frame).ok_or_else(|| {
                        c.error(ItemErrorKind::UnsupportedFrame {
                            command: id,
                            frame: f.frame,
                        })
                    })?;
                    let mut params = [None; 7];
                    for (i, p) in params.iter_mut().enumerate() {
                        *p = c.optional(i as u8 + 1, "payload parameter", (-f64::MAX, f64::MAX))?;
                    }
                    if matches!(frame, ItemFrame::Global(_))
                        && command == PayloadCommand::DoSetRoiLocation
                    {
                        c.lat_lon()?;
                    }
                    MissionItem::Accepted {
                        command,
                        frame,
                        params,
                    }
                }
                None => return Err(c.unsupported_command()),
            },
        })
    }

    fn command(&self) -> link::common::MavCmd {
        self.mav_cmd()
    }

    fn item_frame(&self) -> ItemFrame {
        match self {
            MissionItem::NavWaypoint { position, .. }
            | MissionItem::NavLoiterUnlim { position, .. }
            | MissionItem::NavLoiterTime { position, .. }
            | MissionItem::DoSetHome {
                position: Some(position),
            } => ItemFrame::Global(position.alt_frame),
            MissionItem::NavLand { alt_frame, .. } | MissionItem::NavTakeoff { alt_frame, .. } => {
                ItemFrame::Global(*alt_frame)
            }
            MissionItem::Accepted { frame, .. } => *frame,
            MissionItem::NavReturnToLaunch
            | MissionItem::NavDelay { .. }
            | MissionItem::DoJump { .. }
            | MissionItem::DoChangeSpeed { .. }
            | MissionItem::DoSetHome { position: None } => ItemFrame::Mission,
        }
    }

    fn params(&self) -> [f64; 7] {
        let here = |ll: &Option<crate::item::LatLon>| match ll {
            Some(ll) => (ll.lat_deg, ll.lon_deg),
            None => (0.0, 0.0),
        };
        match self {
            MissionItem::NavWaypoint {
                position: p,
                hold_s,
                acceptance_radius_m,
                pass_radius_m,
                yaw_deg,
            } => [
                *hold_s,
                acceptance_radius_m.unwrap_or(0.0),
                *pass_radius_m,
                opt(*yaw_deg),
                p.lat_deg,
                p.lon_deg,
                p.alt_m,
            ],
            MissionItem::NavLoiterUnlim {
                position: p,
                radius_m,
                yaw_deg,
            } => [
                0.0,
                0.0,
                *radius_m,
                opt(*yaw_deg),
                p.lat_deg,
                p.lon_deg,
                p.alt_m,
            ],
            MissionItem::NavLoiterTime {
                position: p,
                time_s,
                radius_m,
            } => [*time_s, 0.0, *radius_m, 0.0, p.lat_deg, p.lon_deg, p.alt_m],
            MissionItem::NavReturnToLaunch => [0.0; 7],
            MissionItem::NavLand {
                lat_lon,
                alt_m,
                abort_alt_m,
                yaw_deg,
                ..
            } => {
                let (lat, lon) = here(lat_lon);
                [
                    abort_alt_m.unwrap_or(0.0),
                    0.0,
                    0.0,
                    opt(*yaw_deg),
                    lat,
                    lon,
                    *alt_m,
                ]
            }
            MissionItem::NavTakeoff {
                lat_lon,
                alt_m,
                yaw_deg,
                ..
            } => {
                let (lat, lon) = here(lat_lon);
                [0.0, 0.0, 0.0, opt(*yaw_deg), lat, lon, *alt_m]
            }
            MissionItem::NavDelay { seconds } => [*seconds, -1.0, -1.0, -1.0, 0.0, 0.0, 0.0],
            MissionItem::DoJump { target_seq, repeat } => [
                f64::from(*target_seq),
                f64::from(*repeat),
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
            MissionItem::DoChangeSpeed {
                speed_type,
                speed_mps,
                throttle_pct,
            } => [
                speed_type_param(*speed_type),
                change_to_param(*speed_mps),
                change_to_param(*throttle_pct),
                0.0,
                0.0,
                0.0,
                0.0,
            ],
            MissionItem::DoSetHome { position: None } => [1.0, 0.0, 0.0, NAN, 0.0, 0.0, 0.0],
            MissionItem::DoSetHome { position: Some(p) } => {
                [0.0, 0.0, 0.0, NAN, p.lat_deg, p.lon_deg, p.alt_m]
            }
            MissionItem::Accepted { params, .. } => params.map(opt),
        }
    }
}

impl PlanItem for FenceItem {
    const MISSION_TYPE: MissionType = MissionType::Fence;

    fn from_fields(seq: u16, f: &ItemFields) -> Result<Self, ItemError> {
        let c = ParamCheck::new(MissionType::Fence, seq, f);
        let inclusion = || -> Result<FenceZone, ItemError> {
            Ok(FenceZone::Inclusion {
                group: c.whole_or(2, "inclusion group", (0.0, 255.0), 0)? as u8,
            })
        };
        let vertex = |zone| -> Result<FenceItem, ItemError> {
            c.alt_frame()?;
            Ok(FenceItem::PolygonVertex {
                zone,
                vertex_count: c.whole(1, "vertex count", (3.0, 65_535.0))? as u16,
                position: c.lat_lon()?,
            })
        };
        let circle = |zone| -> Result<FenceItem, ItemError> {
            c.alt_frame()?;
            Ok(FenceItem::Circle {
                zone,
                center: c.lat_lon()?,
                // PX4 stores any radius; 0 is a circle with nothing in it (the vehicle
                // ignores it, as PX4 does), a negative one is a mistake.
                radius_m: c.required(1, "radius, m", (0.0, MAX_RADIUS_M))?,
            })
        };
        match f.command {
            5000 => Ok(FenceItem::ReturnPoint {
                position: c.position()?,
            }),
            5001 => vertex(inclusion()?),
            5002 => vertex(FenceZone::Exclusion),
            5003 => circle(inclusion()?),
            5004 => circle(FenceZone::Exclusion),
            _ => Err(c.unsupported_command()),
        }
    }

    fn command(&self) -> link::common::MavCmd {
        self.mav_cmd()
    }

    fn item_frame(&self) -> ItemFrame {
        match self {
            // Vertices and circles have no altitude; QGC sends them in MAV_FRAME_GLOBAL.
            FenceItem::PolygonVertex { .. } | FenceItem::Circle { .. } => {
                ItemFrame::Global(AltFrame::Amsl)
            }
            FenceItem::ReturnPoint { position } => ItemFrame::Global(position.alt_frame),
        }
    }

    fn params(&self) -> [f64; 7] {
        let group = |zone: &FenceZone| match zone {
            FenceZone::Inclusion { group } => f64::from(*group),
            FenceZone::Exclusion => 0.0,
        };
        match self {
            FenceItem::PolygonVertex {
                zone,
                vertex_count,
                position,
            } => [
                f64::from(*vertex_count),
                group(zone),
                0.0,
                0.0,
                position.lat_deg,
                position.lon_deg,
                0.0,
            ],
            FenceItem::Circle {
                zone,
                center,
                radius_m,
            } => [
                *radius_m,
                group(zone),
                0.0,
                0.0,
                center.lat_deg,
                center.lon_deg,
                0.0,
            ],
            FenceItem::ReturnPoint { position: p } => {
                [0.0, 0.0, 0.0, 0.0, p.lat_deg, p.lon_deg, p.alt_m]
            }
        }
    }
}

impl PlanItem for RallyPoint {
    const MISSION_TYPE: MissionType = MissionType::Rally;

    fn from_fields(seq: u16, f: &ItemFields) -> Result<Self, ItemError> {
        let c = ParamCheck::new(MissionType::Rally, seq, f);
        match f.command {
            5100 => Ok(RallyPoint {
                position: c.position()?,
            }),
            _ => Err(c.unsupported_command()),
        }
    }

    fn command(&self) -> link::common::MavCmd {
        link::common::MavCmd::MAV_CMD_NAV_RALLY_POINT
    }

    fn item_frame(&self) -> ItemFrame {
        ItemFrame::Global(self.position.alt_frame)
    }

    fn params(&self) -> [f64; 7] {
        let p = &self.position;
        [0.0, 0.0, 0.0, 0.0, p.lat_deg, p.lon_deg, p.alt_m]
    }
}

fn convert_all<T: PlanItem>(items: &[ItemFields]) -> Result<Vec<T>, ItemError> {
    items
        .iter()
        .enumerate()
        .map(|(i, f)| T::from_fields(u16::try_from(i).unwrap_or(u16::MAX), f))
        .collect()
}

impl PlanList {
    /// Converts a complete transfer (item `i` has seq `i`) and validates the list as a whole.
    pub fn from_fields(kind: MissionType, items: &[ItemFields]) -> Result<Self, ItemError> {
        let list = match kind {
            MissionType::Mission => PlanList::Mission(convert_all(items)?),
            MissionType::Fence => PlanList::Fence(convert_all(items)?),
            MissionType::Rally => PlanList::Rally(convert_all(items)?),
        };
        list.validate()?;
        Ok(list)
    }
}

impl Plan {
    /// Item `seq` of one list as the shared fields.
    pub fn fields(&self, kind: MissionType, seq: u16) -> Option<ItemFields> {
        let i = usize::from(seq);
        match kind {
            MissionType::Mission => self.mission.get(i).map(PlanItem::to_fields),
            MissionType::Fence => self.fence.get(i).map(PlanItem::to_fields),
            MissionType::Rally => self.rally.get(i).map(PlanItem::to_fields),
        }
    }

    /// Item `seq` of one list as a MISSION_ITEM_INT (answer to MISSION_REQUEST_INT).
    pub fn mission_item_int(
        &self,
        kind: MissionType,
        seq: u16,
        target_system: u8,
        target_component: u8,
    ) -> Option<MISSION_ITEM_INT_DATA> {
        let i = usize::from(seq);
        let (s, t, c) = (seq, target_system, target_component);
        match kind {
            MissionType::Mission => self.mission.get(i).map(|m| m.to_mission_item_int(s, t, c)),
            MissionType::Fence => self.fence.get(i).map(|m| m.to_mission_item_int(s, t, c)),
            MissionType::Rally => self.rally.get(i).map(|m| m.to_mission_item_int(s, t, c)),
        }
    }

    /// Item `seq` of one list as a float MISSION_ITEM (answer to MISSION_REQUEST).
    pub fn mission_item(
        &self,
        kind: MissionType,
        seq: u16,
        target_system: u8,
        target_component: u8,
    ) -> Option<MISSION_ITEM_DATA> {
        let i = usize::from(seq);
        let (s, t, c) = (seq, target_system, target_component);
        match kind {
            MissionType::Mission => self.mission.get(i).map(|m| m.to_mission_item(s, t, c)),
            MissionType::Fence => self.fence.get(i).map(|m| m.to_mission_item(s, t, c)),
            MissionType::Rally => self.rally.get(i).map(|m| m.to_mission_item(s, t, c)),
        }
    }
}

/// MISSION_ITEM_INT or MISSION_ITEM `x`/`y` as sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RawCoordinates {
    Int { x: i32, y: i32 },
    Float { x: f32, y: f32 },
}

/// A received MISSION_ITEM_INT / MISSION_ITEM, field for field, with `command`, `frame` and
/// `mission_type` as plain integers so that values the dialect does not know survive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawMissionItem {
    pub target_system: u8,
    pub target_component: u8,
    pub seq: u16,
    pub frame: u8,
    pub command: u16,
    pub current: u8,
    pub autocontinue: u8,
    pub param1: f32,
    pub param2: f32,
    pub param3: f32,
    pub param4: f32,
    pub xy: RawCoordinates,
    pub z: f32,
    /// 0 when absent (MAVLink 1, or a MAVLink 2 payload truncated before it).
    pub mission_type: u8,
}

/// Why a payload is not a mission item.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PayloadError {
    #[error("message {0} is not MISSION_ITEM (39) or MISSION_ITEM_INT (73)")]
    NotAMissionItem(u32),
    #[error("MAVLink 1 payload of {len} bytes is shorter than the {min} bytes of a mission item")]
    Short { len: usize, min: usize },
    #[error("payload of {len} bytes is longer than the {max} bytes of a mission item")]
    Long { len: usize, max: usize },
}

impl RawMissionItem {
    /// Decodes the payload of a MISSION_ITEM_INT (73) or MISSION_ITEM (39) frame.
    ///
    /// MAVLink 2 payloads may be truncated (trailing zeros); they are zero-padded as the
    /// specification requires. MAVLink 1 payloads must hold the 37 base bytes.
    pub fn from_payload(
        message_id: u32,
        payload: &[u8],
        version: MavlinkVersion,
    ) -> Result<Self, PayloadError> {
        if message_id != MISSION_ITEM_ID && message_id != MISSION_ITEM_INT_ID {
            return Err(PayloadError::NotAMissionItem(message_id));
        }
        if payload.len() > MISSION_ITEM_FULL_LEN {
            return Err(PayloadError::Long {
                len: payload.len(),
                max: MISSION_ITEM_FULL_LEN,
            });
        }
        if version == MavlinkVersion::V1 && payload.len() < MISSION_ITEM_BASE_LEN {
            return Err(PayloadError::Short {
                len: payload.len(),
                min: MISSION_ITEM_BASE_LEN,
            });
        }
        let mut b = [0u8; MISSION_ITEM_FULL_LEN];
        b[..payload.len()].copy_from_slice(payload);
        let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        let bytes4 = |i: usize| [b[i], b[i + 1], b[i + 2], b[i + 3]];
        let f32_at = |i: usize| f32::from_le_bytes(bytes4(i));
        let xy = if message_id == MISSION_ITEM_INT_ID {
            RawCoordinates::Int {
                x: i32::from_le_bytes(bytes4(16)),
                y: i32::from_le_bytes(bytes4(20)),
            }
        } else {
            RawCoordinates::Float {
                x: f32_at(16),
                y: f32_at(20),
            }
        };
        Ok(Self {
            param1: f32_at(0),
            param2: f32_at(4),
            param3: f32_at(8),
            param4: f32_at(12),
            xy,
            z: f32_at(24),
            seq: u16_at(28),
            command: u16_at(30),
            target_system: b[32],
            target_component: b[33],
            frame: b[34],
            current: b[35],
            autocontinue: b[36],
            mission_type: b[37],
        })
    }

    /// Encodes the payload as a MAVLink `version` frame carries it (MAVLink 1: no extension;
    /// MAVLink 2: trailing zeros removed).
    pub fn to_payload(&self, version: MavlinkVersion) -> Vec<u8> {
        let mut b = Vec::with_capacity(MISSION_ITEM_FULL_LEN);
        for p in [self.param1, self.param2, self.param3, self.param4] {
            b.extend_from_slice(&p.to_le_bytes());
        }
        match self.xy {
            RawCoordinates::Int { x, y } => {
                b.extend_from_slice(&x.to_le_bytes());
                b.extend_from_slice(&y.to_le_bytes());
            }
            RawCoordinates::Float { x, y } => {
                b.extend_from_slice(&x.to_le_bytes());
                b.extend_from_slice(&y.to_le_bytes());
            }
        }
        b.extend_from_slice(&self.z.to_le_bytes());
        b.extend_from_slice(&self.seq.to_le_bytes());
        b.extend_from_slice(&self.command.to_le_bytes());
        b.extend_from_slice(&[
            self.target_system,
            self.target_component,
            self.frame,
            self.current,
            self.autocontinue,
        ]);
        match version {
            MavlinkVersion::V1 => {}
            MavlinkVersion::V2 => {
                b.push(self.mission_type);
                let keep = b.iter().rposition(|&x| x != 0).map_or(1, |i| i + 1);
                b.truncate(keep);
            }
        }
        b
    }

    pub fn message_id(&self) -> u32 {
        match self.xy {
            RawCoordinates::Int { .. } => MISSION_ITEM_INT_ID,
            RawCoordinates::Float { .. } => MISSION_ITEM_ID,
        }
    }

    pub fn encoding(&self) -> ItemEncoding {
        match self.xy {
            RawCoordinates::Int { .. } => ItemEncoding::Int,
            RawCoordinates::Float { .. } => ItemEncoding::Float,
        }
    }

    /// The list the item is for; `None` for values outside 0..=2.
    pub fn mission_type(&self) -> Option<MissionType> {
        MissionType::from_wire(self.mission_type)
    }

    /// The shared fields, with `x`/`y` scaled to degrees (global frames), plain values
    /// (MAV_FRAME_MISSION) or metres (local frames); INT32_MAX becomes NaN.
    pub fn fields(&self) -> ItemFields {
        let (x, y) = match self.xy {
            RawCoordinates::Int { x, y } => {
                let s = int_xy_scale(self.frame);
                (int_to_param(x, s), int_to_param(y, s))
            }
            RawCoordinates::Float { x, y } => (f64::from(x), f64::from(y)),
        };
        ItemFields {
            command: self.command,
            frame: self.frame,
            params: [
                f64::from(self.param1),
                f64::from(self.param2),
                f64::from(self.param3),
                f64::from(self.param4),
                x,
                y,
                f64::from(self.z),
            ],
            autocontinue: self.autocontinue != 0,
        }
    }

    /// The message rust-mavlink decodes from these bytes; an error when the dialect does not
    /// know the command, frame or mission type (the reason this type exists).
    pub fn to_message(&self) -> Result<MavMessage, String> {
        let payload = self.to_payload(MavlinkVersion::V2);
        MavMessage::parse(MavlinkVersion::V2, self.message_id(), &payload)
            .map_err(|e| e.to_string())
    }
}

/// `From<&$data>` for a MISSION_ITEM_INT or a MISSION_ITEM: the same fields, `x`/`y` kept as
/// [`RawCoordinates::$xy`].
macro_rules! raw_item_from {
    ($data:ty, $xy:ident) => {
        impl From<&$data> for RawMissionItem {
            fn from(m: &$data) -> Self {
                Self {
                    target_system: m.target_system,
                    target_component: m.target_component,
                    seq: m.seq,
                    frame: m.frame as u8,
                    command: m.command as u16,
                    current: m.current,
                    autocontinue: m.autocontinue,
                    param1: m.param1,
                    param2: m.param2,
                    param3: m.param3,
                    param4: m.param4,
                    xy: RawCoordinates::$xy { x: m.x, y: m.y },
                    z: m.z,
                    mission_type: m.mission_type as u8,
                }
            }
        }
    };
}

raw_item_from!(MISSION_ITEM_INT_DATA, Int);
raw_item_from!(MISSION_ITEM_DATA, Float);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::item::{LatLon, MissionPosition};
    use link::common::{MavCmd, MavMissionResult, MavMissionType};
    use link::mavlink::{MavHeader, MessageData};
    use proptest::prelude::*;

    /// Degrees that are exact in degE7 and in f32, so every path round-trips exactly.
    const LAT: f64 = 47.375;
    const LON: f64 = 8.5;

    fn pos(alt_frame: AltFrame) -> MissionPosition {
        MissionPosition {
            lat_deg: LAT,
            lon_deg: LON,
            alt_m: 12.5,
            alt_frame,
        }
    }

    fn every_mission_variant() -> Vec<MissionItem> {
        let ll = Some(LatLon {
            lat_deg: LAT,
            lon_deg: LON,
        });
        vec![
            MissionItem::NavWaypoint {
                position: pos(AltFrame::RelativeHome),
                hold_s: 2.0,
                acceptance_radius_m: Some(1.5),
                pass_radius_m: -2.0,
                yaw_deg: Some(90.0),
            },
            MissionItem::NavWaypoint {
                position: pos(AltFrame::Amsl),
                hold_s: 0.0,
                acceptance_radius_m: None,
                pass_radius_m: 0.0,
                yaw_deg: None,
            },
            MissionItem::NavLoiterUnlim {
                position: pos(AltFrame::Terrain),
                radius_m: 5.0,
                yaw_deg: None,
            },
            MissionItem::NavLoiterTime {
                position: pos(AltFrame::RelativeHome),
                time_s: 3.0,
                radius_m: 0.0,
            },
            MissionItem::NavReturnToLaunch,
            MissionItem::NavLand {
                lat_lon: ll,
                alt_m: 0.0,
                alt_frame: AltFrame::RelativeHome,
                abort_alt_m: Some(5.0),
                yaw_deg: Some(-45.0),
            },
            MissionItem::land_here(),
            MissionItem::takeoff(10.0, AltFrame::RelativeHome),
            MissionItem::NavTakeoff {
                lat_lon: ll,
                alt_m: 500.0,
                alt_frame: AltFrame::Amsl,
                yaw_deg: Some(180.0),
            },
            MissionItem::NavDelay { seconds: 1.5 },
            MissionItem::DoJump {
                target_seq: 0,
                repeat: -1,
            },
            MissionItem::DoChangeSpeed {
                speed_type: SpeedType::Groundspeed,
                speed_mps: ChangeTo::Value(4.0),
                throttle_pct: ChangeTo::NoChange,
            },
            MissionItem::DoChangeSpeed {
                speed_type: SpeedType::Climb,
                speed_mps: ChangeTo::VehicleDefault,
                throttle_pct: ChangeTo::Value(50.0),
            },
            MissionItem::DoSetHome { position: None },
            MissionItem::DoSetHome {
                position: Some(pos(AltFrame::Amsl)),
            },
            MissionItem::Accepted {
                command: PayloadCommand::DoSetRoiLocation,
                frame: ItemFrame::Global(AltFrame::RelativeHome),
                params: [Some(0.0), None, None, None, Some(LAT), Some(LON), Some(3.0)],
            },
            MissionItem::Accepted {
                command: PayloadCommand::DoDigicamControl,
                frame: ItemFrame::Mission,
                params: [
                    Some(1.0),
                    Some(0.0),
                    None,
                    Some(0.0),
                    Some(1.0),
                    Some(0.0),
                    None,
                ],
            },
        ]
    }

    fn every_fence_variant() -> Vec<FenceItem> {
        let c = LatLon {
            lat_deg: LAT,
            lon_deg: LON,
        };
        vec![
            FenceItem::PolygonVertex {
                zone: FenceZone::Inclusion { group: 2 },
                vertex_count: 3,
                position: c,
            },
            FenceItem::PolygonVertex {
                zone: FenceZone::Exclusion,
                vertex_count: 4,
                position: c,
            },
            FenceItem::Circle {
                zone: FenceZone::Inclusion { group: 0 },
                center: c,
                radius_m: 30.0,
            },
            FenceItem::Circle {
                zone: FenceZone::Exclusion,
                center: c,
                radius_m: 7.25,
            },
            FenceItem::ReturnPoint {
                position: pos(AltFrame::RelativeHome),
            },
        ]
    }

    fn round_trips<T: PlanItem + PartialEq + std::fmt::Debug>(items: &[T]) {
        for (seq, item) in items.iter().enumerate() {
            let seq = seq as u16;
            assert_eq!(&T::from_fields(seq, &item.to_fields()).unwrap(), item);
            let int = item.to_mission_item_int(seq, 255, 190);
            assert_eq!(
                (int.seq, int.target_system, int.target_component),
                (seq, 255, 190)
            );
            assert_eq!(int.mission_type, T::MISSION_TYPE.to_mav());
            assert_eq!(&T::from_mission_item_int(&int).unwrap(), item, "{int:?}");
            let float = item.to_mission_item(seq, 255, 190);
            assert_eq!(&T::from_mission_item(&float).unwrap(), item, "{float:?}");
        }
    }

    #[test]
    fn every_variant_round_trips_through_both_messages_and_the_fields() {
        round_trips(&every_mission_variant());
        round_trips(&every_fence_variant());
        round_trips(&[
            RallyPoint {
                position: pos(AltFrame::RelativeHome),
            },
            RallyPoint {
                position: pos(AltFrame::Amsl),
            },
        ]);
    }

    #[test]
    fn degree_values_round_trip_exactly_through_deg_e7() {
        let item = MissionItem::NavWaypoint {
            position: MissionPosition::relative_home(47.397742, 8.545594, 10.0),
            hold_s: 0.0,
            acceptance_radius_m: None,
            pass_radius_m: 0.0,
            yaw_deg: None,
        };
        let int = item.to_mission_item_int(1, 1, 1);
        assert_eq!((int.x, int.y), (473_977_420, 85_455_940));
        assert_eq!(MissionItem::from_mission_item_int(&int).unwrap(), item);
    }

    #[test]
    fn relative_waypoints_are_sent_in_frame_6_int_and_3_float() {
        use MavFrame::*;
        let wp = &every_mission_variant()[0];
        assert_eq!(
            wp.to_mission_item_int(0, 1, 1).frame,
            MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        );
        assert_eq!(
            wp.to_mission_item(0, 1, 1).frame,
            MAV_FRAME_GLOBAL_RELATIVE_ALT
        );
        let amsl = &every_mission_variant()[1];
        assert_eq!(
            amsl.to_mission_item_int(0, 1, 1).frame,
            MAV_FRAME_GLOBAL_INT
        );
        assert_eq!(amsl.to_mission_item(0, 1, 1).frame, MAV_FRAME_GLOBAL);
        let terrain = &every_mission_variant()[2];
        assert_eq!(
            terrain.to_mission_item_int(0, 1, 1).frame,
            MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
        );
        for item in [
            MissionItem::NavReturnToLaunch,
            MissionItem::NavDelay { seconds: 1.0 },
        ] {
            assert_eq!(item.to_mission_item_int(0, 1, 1).frame, MAV_FRAME_MISSION);
        }
        let m = wp.to_mission_item_int(0, 1, 1);
        assert_eq!(
            (m.command, m.autocontinue, m.current),
            (MavCmd::MAV_CMD_NAV_WAYPOINT, 1, 0)
        );
        assert_eq!(m.param4, 90.0);
        assert!(
            amsl.to_mission_item_int(0, 1, 1).param4.is_nan(),
            "unset yaw is NaN"
        );
    }

    #[test]
    fn every_global_frame_is_read_for_positions() {
        for (frame, alt_frame) in [
            (0, AltFrame::Amsl),
            (5, AltFrame::Amsl),
            (3, AltFrame::RelativeHome),
            (6, AltFrame::RelativeHome),
            (10, AltFrame::Terrain),
            (11, AltFrame::Terrain),
        ] {
            let f = ItemFields {
                command: 16,
                frame,
                params: [0.0, 0.0, 0.0, NAN, LAT, LON, 12.5],
                autocontinue: true,
            };
            assert_eq!(
                MissionItem::from_fields(0, &f).unwrap().position(),
                Some(pos(alt_frame))
            );
        }
    }

    /// A fence circle of radius 0 is stored as PX4 stores it; a negative or missing radius is
    /// refused naming the parameter.
    #[test]
    fn a_zero_radius_circle_is_taken_and_a_negative_one_refused() {
        let circle = |command, radius| ItemFields {
            command,
            frame: 0,
            params: [radius, 0.0, 0.0, 0.0, LAT, LON, 0.0],
            autocontinue: false,
        };
        for command in [5003, 5004] {
            match FenceItem::from_fields(4, &circle(command, 0.0)).unwrap() {
                FenceItem::Circle { radius_m, .. } => assert_eq!(radius_m, 0.0),
                other => panic!("{other:?}"),
            }
            for bad in [-1.0, f64::NAN] {
                let e = FenceItem::from_fields(4, &circle(command, bad))
                    .unwrap_err()
                    .to_string();
                assert!(e.contains("item 4") && e.contains("radius"), "{e}");
            }
        }
    }

    #[test]
    fn what_mavsdk_uploads_is_read() {
        // MAVSDK MissionPlan item: waypoint in frame 6 with p4 NaN, DO_CHANGE_SPEED, then RTL
        // with NaN params.
        let wp = MISSION_ITEM_INT_DATA {
            param1: 0.0,
            param2: 1.0,
            param3: 0.0,
            param4: f32::NAN,
            x: 473_977_420,
            y: 85_455_940,
            z: 10.0,
            seq: 0,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            current: 1,
            autocontinue: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        };
        assert!(matches!(
            MissionItem::from_mission_item_int(&wp).unwrap(),
            MissionItem::NavWaypoint {
                acceptance_radius_m: Some(1.0),
                yaw_deg: None,
                ..
            }
        ));
        let speed = MISSION_ITEM_INT_DATA {
            param1: 1.0,
            param2: 5.0,
            param3: -1.0,
            param4: 0.0,
            x: 0,
            y: 0,
            z: f32::NAN,
            command: MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            frame: MavFrame::MAV_FRAME_MISSION,
            ..wp.clone()
        };
        assert_eq!(
            MissionItem::from_mission_item_int(&speed).unwrap(),
            MissionItem::DoChangeSpeed {
                speed_type: SpeedType::Groundspeed,
                speed_mps: ChangeTo::Value(5.0),
                throttle_pct: ChangeTo::NoChange
            }
        );
        let rtl = MISSION_ITEM_INT_DATA {
            param1: f32::NAN,
            param2: f32::NAN,
            param3: f32::NAN,
            param4: f32::NAN,
            x: 0,
            y: 0,
            z: f32::NAN,
            command: MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
            frame: MavFrame::MAV_FRAME_MISSION,
            ..wp
        };
        assert_eq!(
            MissionItem::from_mission_item_int(&rtl).unwrap(),
            MissionItem::NavReturnToLaunch
        );
    }

    #[test]
    fn unset_int_coordinates_are_int32_max() {
        let takeoff = RawMissionItem {
            target_system: 1,
            target_component: 1,
            seq: 0,
            frame: 6,
            command: 22,
            current: 0,
            autocontinue: 1,
            param1: 0.0,
            param2: 0.0,
            param3: 0.0,
            param4: f32::NAN,
            xy: RawCoordinates::Int {
                x: i32::MAX,
                y: i32::MAX,
            },
            z: 5.0,
            mission_type: 0,
        };
        assert!(matches!(
            MissionItem::from_raw(&takeoff).unwrap(),
            MissionItem::NavTakeoff { lat_lon: None, .. }
        ));
        let waypoint = RawMissionItem {
            command: 16,
            ..takeoff
        };
        assert_eq!(
            MissionItem::from_raw(&waypoint)
                .unwrap_err()
                .to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM5_X
        );
    }

    fn sample_int() -> MISSION_ITEM_INT_DATA {
        MISSION_ITEM_INT_DATA {
            param1: 1.5,
            param2: -2.0,
            param3: 3.25,
            param4: f32::NAN,
            x: -473_977_420,
            y: 1_799_999_999,
            z: 488.5,
            seq: 0x1234,
            command: MavCmd::MAV_CMD_NAV_LOITER_TIME,
            target_system: 1,
            target_component: 190,
            frame: MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
            current: 1,
            autocontinue: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_RALLY,
        }
    }

    fn ser<M: MessageData>(m: &M, version: MavlinkVersion) -> Vec<u8> {
        let mut buf = [0u8; 255];
        let n = m.ser(version, &mut buf);
        buf[..n].to_vec()
    }

    fn assert_same(raw: &RawMissionItem, m: &MISSION_ITEM_INT_DATA, mission_type: u8) {
        assert_eq!(raw.param1.to_bits(), m.param1.to_bits());
        assert_eq!(raw.param2.to_bits(), m.param2.to_bits());
        assert_eq!(raw.param3.to_bits(), m.param3.to_bits());
        assert_eq!(raw.param4.to_bits(), m.param4.to_bits());
        assert_eq!(raw.xy, RawCoordinates::Int { x: m.x, y: m.y });
        assert_eq!(raw.z.to_bits(), m.z.to_bits());
        assert_eq!(raw.seq, m.seq);
        assert_eq!(raw.command, m.command as u16);
        assert_eq!(raw.target_system, m.target_system);
        assert_eq!(raw.target_component, m.target_component);
        assert_eq!(raw.frame, m.frame as u8);
        assert_eq!(raw.current, m.current);
        assert_eq!(raw.autocontinue, m.autocontinue);
        assert_eq!(raw.mission_type, mission_type);
    }

    #[test]
    fn hand_decoder_matches_rust_mavlink_in_both_versions() {
        let m = sample_int();
        let v2 = ser(&m, MavlinkVersion::V2);
        assert_eq!(v2.len(), MISSION_ITEM_FULL_LEN);
        let raw = RawMissionItem::from_payload(73, &v2, MavlinkVersion::V2).unwrap();
        assert_same(&raw, &m, 2);
        assert_eq!(raw.to_payload(MavlinkVersion::V2), v2);

        let v1 = ser(&m, MavlinkVersion::V1);
        assert_eq!(v1.len(), MISSION_ITEM_BASE_LEN);
        let raw = RawMissionItem::from_payload(73, &v1, MavlinkVersion::V1).unwrap();
        // MAVLink 1 carries no mission_type: it is the mission.
        assert_same(&raw, &m, 0);
        assert_eq!(raw.to_payload(MavlinkVersion::V1), v1);
    }

    #[test]
    fn truncated_mavlink2_payloads_are_zero_padded() {
        let m = MISSION_ITEM_INT_DATA {
            target_system: 0,
            target_component: 0,
            frame: MavFrame::MAV_FRAME_GLOBAL,
            current: 0,
            autocontinue: 0,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            ..sample_int()
        };
        let v2 = ser(&m, MavlinkVersion::V2);
        assert_eq!(v2.len(), 31, "rust-mavlink drops the zero tail");
        let raw = RawMissionItem::from_payload(73, &v2, MavlinkVersion::V2).unwrap();
        assert_same(&raw, &m, 0);
        assert_eq!(raw.to_payload(MavlinkVersion::V2), v2);

        let zero = RawMissionItem::from_payload(73, &[0], MavlinkVersion::V2).unwrap();
        assert_eq!((zero.seq, zero.command, zero.mission_type), (0, 0, 0));
        assert_eq!(
            RawMissionItem::from_payload(73, &v2, MavlinkVersion::V1),
            Err(PayloadError::Short { len: 31, min: 37 })
        );
        assert_eq!(
            RawMissionItem::from_payload(73, &[0; 39], MavlinkVersion::V2),
            Err(PayloadError::Long { len: 39, max: 38 })
        );
        assert_eq!(
            RawMissionItem::from_payload(76, &v2, MavlinkVersion::V2),
            Err(PayloadError::NotAMissionItem(76))
        );
    }

    #[test]
    fn hand_decoder_reads_float_mission_items() {
        let m = MISSION_ITEM_DATA {
            param1: 0.0,
            param2: 0.0,
            param3: 0.0,
            param4: 0.0,
            x: 47.397742,
            y: 8.545594,
            z: 10.0,
            seq: 3,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            current: 0,
            autocontinue: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        };
        for version in [MavlinkVersion::V1, MavlinkVersion::V2] {
            let payload = ser(&m, version);
            let raw = RawMissionItem::from_payload(39, &payload, version).unwrap();
            assert_eq!(raw, RawMissionItem::from(&m));
            assert_eq!(raw.to_payload(version), payload);
            let item = MissionItem::from_raw(&raw).unwrap();
            let p = item.position().unwrap();
            assert_eq!(p.lat_deg, f64::from(47.397742_f32));
            assert_eq!(p.alt_frame, AltFrame::RelativeHome);
        }
    }

    /// A MAVLink 2 frame around `payload`, with a valid CRC.
    fn v2_frame(message_id: u32, payload: &[u8]) -> Vec<u8> {
        let id = message_id.to_le_bytes();
        let mut f = vec![
            0xFD,
            payload.len() as u8,
            0,
            0,
            7,
            255,
            190,
            id[0],
            id[1],
            id[2],
        ];
        f.extend_from_slice(payload);
        let crc = link::mavlink::calculate_crc(&f[1..], MavMessage::extra_crc(message_id));
        f.extend_from_slice(&crc.to_le_bytes());
        f
    }

    #[test]
    fn unknown_commands_survive_the_raw_path_and_are_unsupported() {
        let raw = RawMissionItem {
            command: 31_337,
            ..RawMissionItem::from(&sample_int())
        };
        let payload = raw.to_payload(MavlinkVersion::V2);
        assert!(
            raw.to_message().is_err(),
            "rust-mavlink cannot represent it"
        );

        let datagram = v2_frame(MISSION_ITEM_INT_ID, &payload);
        let mut decoder = link::codec::Decoder::new();
        let mut seen = None;
        decoder.decode(&datagram, |frame| {
            assert!(frame.message.is_err());
            seen = Some(
                RawMissionItem::from_payload(frame.message_id, frame.payload, frame.version)
                    .unwrap(),
            );
        });
        let decoded = seen.expect("the frame is delivered with its raw payload");
        assert_eq!(decoded.command, 31_337);
        assert_eq!(decoded.seq, 0x1234);
        let e = RallyPoint::from_raw(&decoded).unwrap_err();
        assert_eq!(e.seq, 0x1234);
        crate::error::assert_unsupported(&e, 31_337);
    }

    #[test]
    fn items_sent_through_the_codec_decode_by_hand() {
        for version in [MavlinkVersion::V1, MavlinkVersion::V2] {
            let m = MissionItem::NavLoiterTime {
                position: pos(AltFrame::RelativeHome),
                time_s: 3.0,
                radius_m: 0.0,
            }
            .to_mission_item_int(4, 255, 190);
            let mut buf = Vec::new();
            let header = MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 0,
            };
            link::codec::encode(
                version,
                header,
                &MavMessage::MISSION_ITEM_INT(m.clone()),
                &mut buf,
            );
            let mut decoder = link::codec::Decoder::new();
            let mut raws = Vec::new();
            decoder.decode(&buf, |f| {
                raws.push(RawMissionItem::from_payload(
                    f.message_id,
                    f.payload,
                    f.version,
                ))
            });
            let raw = raws.pop().unwrap().unwrap();
            assert_same(&raw, &m, 0);
            assert!(matches!(
                MissionItem::from_raw(&raw).unwrap(),
                MissionItem::NavLoiterTime { time_s: 3.0, .. }
            ));
        }
    }

    #[test]
    fn plan_answers_requests_per_list() {
        let plan = Plan {
            mission: every_mission_variant(),
            fence: every_fence_variant(),
            rally: vec![RallyPoint {
                position: pos(AltFrame::RelativeHome),
            }],
            ..Plan::default()
        };
        let f = plan
            .mission_item_int(MissionType::Fence, 2, 255, 0)
            .unwrap();
        assert_eq!(f.command, MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION);
        assert_eq!(f.mission_type, MavMissionType::MAV_MISSION_TYPE_FENCE);
        let r = plan.mission_item(MissionType::Rally, 0, 255, 0).unwrap();
        assert_eq!(r.command, MavCmd::MAV_CMD_NAV_RALLY_POINT);
        assert!(plan
            .mission_item_int(MissionType::Rally, 1, 255, 0)
            .is_none());
        assert_eq!(plan.fields(MissionType::Mission, 4).unwrap().command, 20);
        let fields: Vec<ItemFields> = plan.rally.iter().map(PlanItem::to_fields).collect();
        assert_eq!(
            PlanList::from_fields(MissionType::Rally, &fields).unwrap(),
            plan.list(MissionType::Rally)
        );
    }

    const COMMANDS: [MavCmd; 8] = [
        MavCmd::MAV_CMD_NAV_WAYPOINT,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        MavCmd::MAV_CMD_NAV_LAND,
        MavCmd::MAV_CMD_DO_JUMP,
        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
        MavCmd::MAV_CMD_NAV_RALLY_POINT,
        MavCmd::MAV_CMD_IMAGE_START_CAPTURE,
    ];
    const FRAMES: [MavFrame; 7] = [
        MavFrame::MAV_FRAME_GLOBAL,
        MavFrame::MAV_FRAME_MISSION,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        MavFrame::MAV_FRAME_GLOBAL_INT,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
        MavFrame::MAV_FRAME_LOCAL_NED,
    ];
    const TYPES: [MavMissionType; 3] = [
        MavMissionType::MAV_MISSION_TYPE_MISSION,
        MavMissionType::MAV_MISSION_TYPE_FENCE,
        MavMissionType::MAV_MISSION_TYPE_RALLY,
    ];

    fn any_f32() -> impl Strategy<Value = f32> {
        any::<u32>().prop_map(f32::from_bits)
    }

    prop_compose! {
        fn any_mission_item_int()(
            p in [any_f32(), any_f32(), any_f32(), any_f32(), any_f32()],
            x in any::<i32>(), y in any::<i32>(),
            seq in any::<u16>(),
            command in prop::sample::select(&COMMANDS[..]),
            target in any::<(u8, u8)>(),
            frame in prop::sample::select(&FRAMES[..]),
            current in 0u8..=1, autocontinue in 0u8..=1,
            mission_type in prop::sample::select(&TYPES[..]),
        ) -> MISSION_ITEM_INT_DATA {
            MISSION_ITEM_INT_DATA {
                param1: p[0], param2: p[1], param3: p[2], param4: p[3], x, y, z: p[4], seq,
                command, target_system: target.0, target_component: target.1, frame,
                current, autocontinue, mission_type,
            }
        }
    }

    proptest! {
        #[test]
        fn hand_decoder_agrees_with_rust_mavlink(m in any_mission_item_int()) {
            let v2 = ser(&m, MavlinkVersion::V2);
            let raw = RawMissionItem::from_payload(73, &v2, MavlinkVersion::V2).unwrap();
            assert_same(&raw, &m, m.mission_type as u8);
            prop_assert_eq!(raw.to_payload(MavlinkVersion::V2), v2.clone());
            // And rust-mavlink decodes the hand-encoded bytes back to the same message.
            let back = MISSION_ITEM_INT_DATA::deser(MavlinkVersion::V2, &raw.to_payload(MavlinkVersion::V2)).unwrap();
            prop_assert_eq!(ser(&back, MavlinkVersion::V2), v2);

            let v1 = ser(&m, MavlinkVersion::V1);
            let raw = RawMissionItem::from_payload(73, &v1, MavlinkVersion::V1).unwrap();
            assert_same(&raw, &m, 0);
            prop_assert_eq!(raw.to_payload(MavlinkVersion::V1), v1);
        }

        #[test]
        fn any_command_survives_encode_and_decode(command in any::<u16>(), frame in any::<u8>(),
                                                  seq in any::<u16>(), x in any::<i32>()) {
            let raw = RawMissionItem {
                command, frame, seq, xy: RawCoordinates::Int { x, y: -x },
                ..RawMissionItem::from(&sample_int())
            };
            for version in [MavlinkVersion::V1, MavlinkVersion::V2] {
                let back = RawMissionItem::from_payload(73, &raw.to_payload(version), version).unwrap();
                prop_assert_eq!(back.command, command);
                prop_assert_eq!(back.frame, frame);
                prop_assert_eq!(back.seq, seq);
                prop_assert_eq!(back.xy, raw.xy);
            }
        }

        #[test]
        fn waypoint_coordinates_round_trip_exactly_in_deg_e7(
            lat_e7 in -900_000_000i32..=900_000_000,
            lon_e7 in -1_800_000_000i32..=1_800_000_000,
            alt in -1000.0f32..10_000.0,
        ) {
            let m = MISSION_ITEM_INT_DATA {
                param4: f32::NAN,
                x: lat_e7,
                y: lon_e7,
                z: alt,
                command: MavCmd::MAV_CMD_NAV_WAYPOINT,
                frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                param1: 0.0, param2: 0.0, param3: 0.0,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                ..sample_int()
            };
            let item = MissionItem::from_mission_item_int(&m).unwrap();
            let back = item.to_mission_item_int(m.seq, 1, 1);
            prop_assert_eq!((back.x, back.y, back.z.to_bits()), (lat_e7, lon_e7, alt.to_bits()));
        }
    }
}
