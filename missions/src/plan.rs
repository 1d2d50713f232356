//! QGroundControl `.plan` files (JSON; QGC dev guide, "Plan File Format"): `fileType` "Plan",
//! `version` 1, a `mission` (version 2) with `items` and `plannedHomePosition`, an optional
//! `geoFence` (version 2: `polygons`, `circles`, optional `breachReturn`) and optional
//! `rallyPoints` (version 2: `points`).
//!
//! Reading:
//! * `SimpleItem`s carry `command`, `frame`, `params` (7 numbers, `null` = NaN) and
//!   `autoContinue`; these are what QGC sends, so they are what is read. `Altitude`,
//!   `AltitudeMode` and `AMSLAltAboveTerrain` are QGC's editor state and are ignored.
//! * `ComplexItem`s (survey, corridor scan, structure scan) expand into many items only QGC
//!   knows how to generate; they are refused with an error naming the item.
//! * DO_JUMP param 1 in a file is the target's `doJumpId` (QGC numbers items from 1; home is 0).
//!   It is resolved to the target's index in the mission. Items without `doJumpId` are numbered
//!   as QGC numbers simple items: index + 1.
//! * Fence vertices and circles have no altitude. The breach return point and rally points
//!   are above home, as QGC uploads them (MAV_FRAME_GLOBAL_RELATIVE_ALT).
//! * Everything is validated ([`mod@crate::validate`]); errors name the JSON path and the field.
//!
//! Writing produces what QGC writes (keys sorted, 4-space indent, PX4 quadrotor defaults for
//! `firmwareType`, `vehicleType`, speeds), with full `f64` precision so that
//! parse -> write -> parse is exact. A plan that the format cannot express (no planned home,
//! AMSL rally points, inclusion groups other than 0) is an error, not an approximation.

use serde_json::{json, Map, Value};

use link::geo::Geodetic;

use crate::error::ItemError;
use crate::fence::Geofence;
use crate::item::{AltFrame, FenceItem, FenceZone, ItemFrame, MissionItem, Plan, RallyPoint};
use crate::validate;
use crate::wire::{ItemFields, PlanItem};

const CMD_DO_JUMP: u16 = 177;
const FRAME_GLOBAL: u8 = 0;
const FRAME_GLOBAL_RELATIVE_ALT: u8 = 3;
/// QGC's `AltitudeMode` values (QGroundControlQmlGlobal::AltMode).
const QGC_ALT_RELATIVE: u8 = 1;
const QGC_ALT_ABSOLUTE: u8 = 2;
const QGC_ALT_TERRAIN_FRAME: u8 = 4;
/// MAV_AUTOPILOT_PX4 and MAV_TYPE_QUADROTOR, as this vehicle reports itself.
const FIRMWARE_TYPE: u8 = 12;
const VEHICLE_TYPE: u8 = 2;

/// Why a `.plan` file cannot be read or a plan cannot be written as one.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum PlanFileError {
    #[error("not valid JSON: {0}")]
    Json(String),
    #[error("{path}: {fault}")]
    Field { path: String, fault: FieldFault },
    #[error("{path}: {error}")]
    Item { path: String, error: ItemError },
    #[error("{path}: ComplexItem {complex_type:?} is not supported; convert it to waypoints in QGC (Plan view, the item's menu) and save again")]
    ComplexItem { path: String, complex_type: String },
    #[error("{path}: DO_JUMP target doJumpId {do_jump_id} matches no mission item")]
    JumpTarget { path: String, do_jump_id: f64 },
    #[error("cannot write {what} to a .plan file: {reason}")]
    Unrepresentable {
        what: &'static str,
        reason: &'static str,
    },
}

/// What is wrong with one JSON field.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum FieldFault {
    #[error("missing")]
    Missing,
    #[error("expected {0}")]
    Expected(&'static str),
    #[error("{found} is not supported (expected {expected})")]
    Unsupported {
        found: String,
        expected: &'static str,
    },
    #[error("version {found} is not supported (expected {expected})")]
    Version { found: u64, expected: u64 },
    #[error("{0}")]
    Home(link::geo::HomeError),
}

/// A JSON value and where it is in the file.
struct At<'a> {
    value: &'a Value,
    path: String,
}

impl<'a> At<'a> {
    fn fault(&self, fault: FieldFault) -> PlanFileError {
        PlanFileError::Field {
            path: self.path.clone(),
            fault,
        }
    }

    fn child(&self, key: &str) -> Option<At<'a>> {
        let path = if self.path.is_empty() {
            key.to_string()
        } else {
            format!("{}.{key}", self.path)
        };
        self.value.get(key).map(|value| At { value, path })
    }

    fn get(&self, key: &str) -> Result<At<'a>, PlanFileError> {
        self.child(key).ok_or_else(|| {
            let path = if self.path.is_empty() {
                key.to_string()
            } else {
                format!("{}.{key}", self.path)
            };
            PlanFileError::Field {
                path,
                fault: FieldFault::Missing,
            }
        })
    }

    fn array(&self) -> Result<Vec<At<'a>>, PlanFileError> {
        let v = self
            .value
            .as_array()
            .ok_or_else(|| self.fault(FieldFault::Expected("an array")))?;
        Ok(v.iter()
            .enumerate()
            .map(|(i, value)| At {
                value,
                path: format!("{}[{i}]", self.path),
            })
            .collect())
    }

    /// An array, or an empty one when the key is absent.
    fn array_or_empty(&self, key: &str) -> Result<Vec<At<'a>>, PlanFileError> {
        self.child(key).map_or(Ok(Vec::new()), |a| a.array())
    }

    fn number(&self) -> Result<f64, PlanFileError> {
        self.value
            .as_f64()
            .ok_or_else(|| self.fault(FieldFault::Expected("a number")))
    }

    /// A number, `null` meaning NaN (QGC writes NaN params as `null`).
    fn number_or_null(&self) -> Result<f64, PlanFileError> {
        if self.value.is_null() {
            Ok(f64::NAN)
        } else {
            self.number()
        }
    }

    fn unsigned(&self, max: u64) -> Result<u64, PlanFileError> {
        self.value
            .as_u64()
            .filter(|v| *v <= max)
            .ok_or_else(|| self.fault(FieldFault::Expected("a whole number in range")))
    }

    fn boolean(&self) -> Result<bool, PlanFileError> {
        self.value
            .as_bool()
            .ok_or_else(|| self.fault(FieldFault::Expected("true or false")))
    }

    fn string(&self) -> Result<&'a str, PlanFileError> {
        self.value
            .as_str()
            .ok_or_else(|| self.fault(FieldFault::Expected("a string")))
    }

    fn expect_version(&self, expected: u64) -> Result<(), PlanFileError> {
        let v = self.get("version")?;
        let found = v.unsigned(u64::MAX)?;
        if found != expected {
            return Err(v.fault(FieldFault::Version { found, expected }));
        }
        Ok(())
    }

    /// `[lat, lon]` or `[lat, lon, alt]`.
    fn coordinate(&self, with_alt: bool) -> Result<(f64, f64, f64), PlanFileError> {
        let a = self.array()?;
        let n = if with_alt { 3 } else { 2 };
        if a.len() != n {
            return Err(self.fault(FieldFault::Expected(if with_alt {
                "[latitude, longitude, altitude]"
            } else {
                "[latitude, longitude]"
            })));
        }
        let alt = if with_alt { a[2].number()? } else { 0.0 };
        Ok((a[0].number()?, a[1].number()?, alt))
    }
}

fn item_error(path: &str, error: ItemError) -> PlanFileError {
    PlanFileError::Item {
        path: path.to_string(),
        error,
    }
}

/// Reads and validates a `.plan` file.
pub fn parse_plan(text: &str) -> Result<Plan, PlanFileError> {
    let root: Value = serde_json::from_str(text).map_err(|e| PlanFileError::Json(e.to_string()))?;
    let root = At {
        value: &root,
        path: String::new(),
    };
    let file_type = root.get("fileType")?;
    if file_type.string()? != "Plan" {
        return Err(file_type.fault(FieldFault::Unsupported {
            found: format!("{:?}", file_type.string()?),
            expected: "\"Plan\"",
        }));
    }
    root.expect_version(1)?;
    let mission = root.get("mission")?;
    mission.expect_version(2)?;
    let home = mission.get("plannedHomePosition")?;
    let (lat, lon, alt) = home.coordinate(true)?;
    let planned_home = Geodetic::new(lat, lon, alt).map_err(|e| home.fault(FieldFault::Home(e)))?;

    let mut plan = Plan {
        planned_home: Some(planned_home),
        mission: parse_mission_items(&mission.get("items")?)?,
        ..Plan::default()
    };
    if let Some(fence) = root.child("geoFence") {
        plan.fence = parse_fence(&fence)?;
    }
    if let Some(rally) = root.child("rallyPoints") {
        plan.rally = parse_rally(&rally)?;
    }
    Ok(plan)
}

fn parse_mission_items(items: &At<'_>) -> Result<Vec<MissionItem>, PlanFileError> {
    let items = items.array()?;
    let mut simple: Vec<(String, ItemFields, f64)> = Vec::with_capacity(items.len());
    for (i, item) in items.iter().enumerate() {
        let kind = item.get("type")?;
        match kind.string()? {
            "SimpleItem" => {}
            "ComplexItem" => {
                let complex_type = item
                    .child("complexItemType")
                    .and_then(|t| t.value.as_str().map(str::to_string))
                    .unwrap_or_else(|| "?".to_string());
                return Err(PlanFileError::ComplexItem {
                    path: item.path.clone(),
                    complex_type,
                });
            }
            other => {
                return Err(kind.fault(FieldFault::Unsupported {
                    found: format!("{other:?}"),
                    expected: "\"SimpleItem\"",
                }))
            }
        }
        let params_at = item.get("params")?;
        let params = params_at.array()?;
        if params.len() != 7 {
            return Err(params_at.fault(FieldFault::Expected("7 params")));
        }
        let mut p = [0.0; 7];
        for (slot, at) in p.iter_mut().zip(&params) {
            *slot = at.number_or_null()?;
        }
        let do_jump_id = match item.child("doJumpId") {
            Some(id) => id.number()?,
            None => (i + 1) as f64,
        };
        let fields = ItemFields {
            command: item.get("command")?.unsigned(u64::from(u16::MAX))? as u16,
            frame: item.get("frame")?.unsigned(u64::from(u8::MAX))? as u8,
            params: p,
            autocontinue: item.get("autoContinue")?.boolean()?,
        };
        simple.push((item.path.clone(), fields, do_jump_id));
    }
    let mut mission = Vec::with_capacity(simple.len());
    for (i, (path, fields, _)) in simple.iter().enumerate() {
        let mut fields = *fields;
        if fields.command == CMD_DO_JUMP {
            let do_jump_id = fields.params[0];
            let target = simple
                .iter()
                .position(|(_, _, id)| *id == do_jump_id)
                .ok_or_else(|| PlanFileError::JumpTarget {
                    path: format!("{path}.params[0]"),
                    do_jump_id,
                })?;
            fields.params[0] = target as f64;
        }
        let seq = u16::try_from(i).unwrap_or(u16::MAX);
        mission.push(MissionItem::from_fields(seq, &fields).map_err(|e| item_error(path, e))?);
    }
    validate::validate_mission(&mission)
        .map_err(|e| item_error(&simple[usize::from(e.seq)].0, e))?;
    Ok(mission)
}

fn parse_fence(fence: &At<'_>) -> Result<Vec<FenceItem>, PlanFileError> {
    fence.expect_version(2)?;
    let mut items = Vec::new();
    let mut paths = Vec::new();
    let mut push = |path: String, fields: ItemFields| -> Result<(), PlanFileError> {
        let seq = u16::try_from(items.len()).unwrap_or(u16::MAX);
        items.push(FenceItem::from_fields(seq, &fields).map_err(|e| item_error(&path, e))?);
        paths.push(path);
        Ok(())
    };
    let fields = |command, frame, params| ItemFields {
        command,
        frame,
        params,
        autocontinue: true,
    };
    for polygon in fence.array_or_empty("polygons")? {
        let inclusion = polygon.get("inclusion")?.boolean()?;
        let command = if inclusion { 5001 } else { 5002 };
        let vertices = polygon.get("polygon")?.array()?;
        let n = vertices.len() as f64;
        for v in &vertices {
            let (lat, lon, _) = v.coordinate(false)?;
            push(
                v.path.clone(),
                fields(command, FRAME_GLOBAL, [n, 0.0, 0.0, 0.0, lat, lon, 0.0]),
            )?;
        }
    }
    for circle in fence.array_or_empty("circles")? {
        let inclusion = circle.get("inclusion")?.boolean()?;
        let shape = circle.get("circle")?;
        let (lat, lon, _) = shape.get("center")?.coordinate(false)?;
        let radius = shape.get("radius")?.number()?;
        push(
            circle.path.clone(),
            fields(
                if inclusion { 5003 } else { 5004 },
                FRAME_GLOBAL,
                [radius, 0.0, 0.0, 0.0, lat, lon, 0.0],
            ),
        )?;
    }
    if let Some(ret) = fence.child("breachReturn") {
        let (lat, lon, alt) = ret.coordinate(true)?;
        push(
            ret.path.clone(),
            fields(
                5000,
                FRAME_GLOBAL_RELATIVE_ALT,
                [0.0, 0.0, 0.0, 0.0, lat, lon, alt],
            ),
        )?;
    }
    validate::validate_fence(&items).map_err(|e| item_error(&paths[usize::from(e.seq)], e))?;
    Ok(items)
}

fn parse_rally(rally: &At<'_>) -> Result<Vec<RallyPoint>, PlanFileError> {
    rally.expect_version(2)?;
    let mut points = Vec::new();
    for (i, p) in rally.array_or_empty("points")?.iter().enumerate() {
        let (lat, lon, alt) = p.coordinate(true)?;
        let fields = ItemFields {
            command: 5100,
            frame: FRAME_GLOBAL_RELATIVE_ALT,
            params: [0.0, 0.0, 0.0, 0.0, lat, lon, alt],
            autocontinue: true,
        };
        let seq = u16::try_from(i).unwrap_or(u16::MAX);
        points.push(RallyPoint::from_fields(seq, &fields).map_err(|e| item_error(&p.path, e))?);
    }
    Ok(points)
}

/// JSON for a param: NaN becomes `null`, as QGC writes it.
fn param_json(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

fn qgc_altitude_mode(frame: AltFrame) -> u8 {
    match frame {
        AltFrame::Amsl => QGC_ALT_ABSOLUTE,
        AltFrame::RelativeHome => QGC_ALT_RELATIVE,
        AltFrame::Terrain => QGC_ALT_TERRAIN_FRAME,
    }
}

/// Writes a plan as a `.plan` file (validated first).
pub fn write_plan(plan: &Plan) -> Result<String, PlanFileError> {
    validate::validate_mission(&plan.mission)
        .map_err(|e| item_error(&format!("mission.items[{}]", e.seq), e))?;
    let home = plan.planned_home.ok_or(PlanFileError::Unrepresentable {
        what: "the plan",
        reason: "it has no planned home position (QGC requires plannedHomePosition)",
    })?;
    let mut items = Vec::with_capacity(plan.mission.len());
    for (i, item) in plan.mission.iter().enumerate() {
        let mut fields = item.to_fields();
        if let MissionItem::DoJump { target_seq, .. } = item {
            fields.params[0] = f64::from(*target_seq) + 1.0;
        }
        let mut obj = Map::new();
        obj.insert("autoContinue".into(), json!(true));
        obj.insert("command".into(), json!(fields.command));
        obj.insert("doJumpId".into(), json!(i + 1));
        obj.insert("frame".into(), json!(fields.frame));
        obj.insert(
            "params".into(),
            Value::Array(fields.params.iter().map(|p| param_json(*p)).collect()),
        );
        obj.insert("type".into(), json!("SimpleItem"));
        if let ItemFrame::Global(alt_frame) = item.item_frame() {
            obj.insert("AMSLAltAboveTerrain".into(), Value::Null);
            obj.insert("Altitude".into(), param_json(fields.params[6]));
            obj.insert("AltitudeMode".into(), json!(qgc_altitude_mode(alt_frame)));
        }
        items.push(Value::Object(obj));
    }

    validate::validate_fence(&plan.fence).map_err(|e| item_error("geoFence", e))?;
    let fence = Geofence::from_items(&plan.fence).map_err(|e| item_error("geoFence", e))?;
    let inclusion = |zone: FenceZone| -> Result<bool, PlanFileError> {
        match zone {
            FenceZone::Inclusion { group: 0 } => Ok(true),
            FenceZone::Inclusion { .. } => Err(PlanFileError::Unrepresentable {
                what: "a fence zone",
                reason: "QGC plans have no inclusion groups other than 0",
            }),
            FenceZone::Exclusion => Ok(false),
        }
    };
    let mut polygons = Vec::new();
    for p in &fence.polygons {
        polygons.push(json!({
            "inclusion": inclusion(p.zone)?,
            "polygon": p.vertices.iter().map(|v| json!([v.lat_deg, v.lon_deg])).collect::<Vec<_>>(),
            "version": 1,
        }));
    }
    let mut circles = Vec::new();
    for c in &fence.circles {
        circles.push(json!({
            "circle": { "center": [c.center.lat_deg, c.center.lon_deg], "radius": c.radius_m },
            "inclusion": inclusion(c.zone)?,
            "version": 1,
        }));
    }
    let mut geo_fence = json!({ "circles": circles, "polygons": polygons, "version": 2 });
    if let Some(p) = fence.return_point {
        if p.alt_frame != AltFrame::RelativeHome {
            return Err(PlanFileError::Unrepresentable {
                what: "the fence return point",
                reason: "QGC plans hold it with its altitude above home",
            });
        }
        geo_fence["breachReturn"] = json!([p.lat_deg, p.lon_deg, p.alt_m]);
    }

    validate::validate_rally(&plan.rally)
        .map_err(|e| item_error(&format!("rallyPoints.points[{}]", e.seq), e))?;
    let mut points = Vec::new();
    for r in &plan.rally {
        let p = r.position;
        if p.alt_frame != AltFrame::RelativeHome {
            return Err(PlanFileError::Unrepresentable {
                what: "a rally point",
                reason: "QGC plans hold rally points with their altitude above home",
            });
        }
        points.push(json!([p.lat_deg, p.lon_deg, p.alt_m]));
    }

    let doc = json!({
        "fileType": "Plan",
        "geoFence": geo_fence,
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 15,
            "firmwareType": FIRMWARE_TYPE,
            "globalPlanAltitudeMode": QGC_ALT_RELATIVE,
            "hoverSpeed": 5,
            "items": items,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_amsl_m],
            "vehicleType": VEHICLE_TYPE,
            "version": 2,
        },
        "rallyPoints": { "points": points, "version": 2 },
        "version": 1,
    });
    let mut out = Vec::new();
    let formatter = serde_json::ser::PrettyFormatter::with_indent(b"    ");
    let mut ser = serde_json::Serializer::with_formatter(&mut out, formatter);
    serde::Serialize::serialize(&doc, &mut ser).map_err(|e| PlanFileError::Json(e.to_string()))?;
    out.push(b'\n');
    String::from_utf8(out).map_err(|e| PlanFileError::Json(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::item::{ChangeTo, LatLon, MissionPosition, PayloadCommand, SpeedType};

    fn home() -> Geodetic {
        Geodetic::DEFAULT_HOME
    }

    fn every_variant_plan() -> Plan {
        let p = |n: f64, e: f64, alt: f64| {
            MissionPosition::relative_home(47.397742 + n * 1e-5, 8.545594 + e * 1e-5, alt)
        };
        Plan {
            planned_home: Some(home()),
            mission: vec![
                MissionItem::NavTakeoff {
                    lat_lon: None,
                    alt_m: 10.0,
                    alt_frame: AltFrame::RelativeHome,
                    yaw_deg: None,
                },
                MissionItem::DoChangeSpeed {
                    speed_type: SpeedType::Groundspeed,
                    speed_mps: ChangeTo::Value(4.5),
                    throttle_pct: ChangeTo::NoChange,
                },
                MissionItem::NavWaypoint {
                    position: p(1.0, 1.0, 10.0),
                    hold_s: 2.0,
                    acceptance_radius_m: Some(1.5),
                    pass_radius_m: 0.0,
                    yaw_deg: Some(90.0),
                },
                MissionItem::NavWaypoint {
                    position: MissionPosition::amsl(47.3978, 8.5457, 500.123456789),
                    hold_s: 0.0,
                    acceptance_radius_m: None,
                    pass_radius_m: -3.0,
                    yaw_deg: None,
                },
                MissionItem::NavLoiterTime {
                    position: MissionPosition {
                        alt_frame: AltFrame::Terrain,
                        ..p(2.0, -1.0, 12.0)
                    },
                    time_s: 3.0,
                    radius_m: 0.0,
                },
                MissionItem::DoJump {
                    target_seq: 2,
                    repeat: 1,
                },
                MissionItem::NavDelay { seconds: 1.25 },
                MissionItem::Accepted {
                    command: PayloadCommand::ImageStartCapture,
                    frame: ItemFrame::Mission,
                    params: [Some(0.0), Some(2.0), Some(0.0), Some(0.0), None, None, None],
                },
                MissionItem::DoSetHome { position: None },
                MissionItem::NavLoiterUnlim {
                    position: p(0.0, 0.0, 8.0),
                    radius_m: 0.0,
                    yaw_deg: None,
                },
                MissionItem::NavReturnToLaunch,
                MissionItem::NavLand {
                    lat_lon: Some(LatLon {
                        lat_deg: 47.397742,
                        lon_deg: 8.545594,
                    }),
                    alt_m: 0.0,
                    alt_frame: AltFrame::RelativeHome,
                    abort_alt_m: None,
                    yaw_deg: None,
                },
            ],
            fence: Geofence {
                polygons: vec![crate::fence::FencePolygon {
                    zone: FenceZone::Inclusion { group: 0 },
                    vertices: vec![
                        LatLon {
                            lat_deg: 47.3981,
                            lon_deg: 8.5451,
                        },
                        LatLon {
                            lat_deg: 47.3981,
                            lon_deg: 8.5461,
                        },
                        LatLon {
                            lat_deg: 47.3974,
                            lon_deg: 8.5461,
                        },
                    ],
                }],
                circles: vec![crate::fence::FenceCircle {
                    zone: FenceZone::Exclusion,
                    center: LatLon {
                        lat_deg: 47.3979,
                        lon_deg: 8.5458,
                    },
                    radius_m: 5.5,
                }],
                return_point: Some(p(0.5, 0.5, 15.0)),
            }
            .to_items(),
            rally: vec![RallyPoint {
                position: p(-2.0, 3.0, 20.0),
            }],
        }
    }

    #[test]
    fn write_then_parse_is_exact_for_every_variant() {
        let plan = every_variant_plan();
        let text = write_plan(&plan).unwrap();
        let back = parse_plan(&text).unwrap();
        assert_eq!(back, plan);
        assert_eq!(write_plan(&back).unwrap(), text);
    }

    #[test]
    fn written_jumps_use_qgc_do_jump_ids() {
        let text = write_plan(&every_variant_plan()).unwrap();
        let v: Value = serde_json::from_str(&text).unwrap();
        let jump = &v["mission"]["items"][5];
        assert_eq!(jump["command"], json!(177));
        // Target index 2 is doJumpId 3.
        assert_eq!(jump["params"][0], json!(3.0));
        assert_eq!(v["mission"]["items"][2]["doJumpId"], json!(3));
        assert_eq!(v["mission"]["items"][2]["frame"], json!(3));
        assert_eq!(v["mission"]["items"][2]["AltitudeMode"], json!(1));
        assert_eq!(v["mission"]["items"][0]["params"][3], Value::Null);
    }

    const QGC_MINIMAL: &str = r#"{
        "fileType": "Plan",
        "geoFence": { "circles": [], "polygons": [], "version": 2 },
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 15, "firmwareType": 12, "globalPlanAltitudeMode": 1, "hoverSpeed": 5,
            "items": [
                { "AMSLAltAboveTerrain": null, "Altitude": 50, "AltitudeMode": 1, "autoContinue": true,
                  "command": 22, "doJumpId": 1, "frame": 3,
                  "params": [15, 0, 0, null, 47.3985099, 8.5451002, 50], "type": "SimpleItem" },
                { "autoContinue": true, "command": 177, "doJumpId": 2, "frame": 2,
                  "params": [1, 3, 0, 0, 0, 0, 0], "type": "SimpleItem" }
            ],
            "plannedHomePosition": [47.3977419, 8.545594, 487.989],
            "vehicleType": 2, "version": 2
        },
        "rallyPoints": { "points": [], "version": 2 },
        "version": 1
    }"#;

    #[test]
    fn reads_the_qgc_documentation_example() {
        let plan = parse_plan(QGC_MINIMAL).unwrap();
        assert_eq!(
            plan.mission[0],
            MissionItem::NavTakeoff {
                lat_lon: Some(LatLon {
                    lat_deg: 47.3985099,
                    lon_deg: 8.5451002
                }),
                alt_m: 50.0,
                alt_frame: AltFrame::RelativeHome,
                yaw_deg: None,
            }
        );
        assert_eq!(
            plan.mission[1],
            MissionItem::DoJump {
                target_seq: 0,
                repeat: 3
            }
        );
        assert_eq!(plan.planned_home.unwrap().alt_amsl_m, 487.989);
    }

    #[test]
    fn complex_items_are_refused_by_name() {
        let text = QGC_MINIMAL.replace(
            r#""type": "SimpleItem" }
            ]"#,
            r#""type": "SimpleItem" },
                { "type": "ComplexItem", "complexItemType": "survey", "version": 4 }
            ]"#,
        );
        let e = parse_plan(&text).unwrap_err();
        assert_eq!(
            e,
            PlanFileError::ComplexItem {
                path: "mission.items[2]".into(),
                complex_type: "survey".into()
            }
        );
        assert!(e
            .to_string()
            .contains("mission.items[2]: ComplexItem \"survey\""));
    }

    #[test]
    fn errors_name_the_item_and_field() {
        let bad_lat = QGC_MINIMAL.replace("47.3985099", "147.3985099");
        let e = parse_plan(&bad_lat).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("mission.items[0]: mission item 0: param5 (latitude, deg)"),
            "{e}"
        );
        let bad_jump = QGC_MINIMAL.replace("[1, 3, 0, 0, 0, 0, 0]", "[9, 3, 0, 0, 0, 0, 0]");
        assert_eq!(
            parse_plan(&bad_jump).unwrap_err(),
            PlanFileError::JumpTarget {
                path: "mission.items[1].params[0]".into(),
                do_jump_id: 9.0
            }
        );
        let unknown = QGC_MINIMAL.replace(r#""command": 177"#, r#""command": 31000"#);
        let e = parse_plan(&unknown).unwrap_err();
        assert!(
            e.to_string().contains("command 31000 is not supported"),
            "{e}"
        );
        let no_params = QGC_MINIMAL.replace(r#""params": [1, 3, 0, 0, 0, 0, 0], "#, "");
        assert_eq!(
            parse_plan(&no_params).unwrap_err().to_string(),
            "mission.items[1].params: missing"
        );
        let wrong_type = QGC_MINIMAL.replace(r#""fileType": "Plan""#, r#""fileType": "Mission""#);
        assert!(parse_plan(&wrong_type)
            .unwrap_err()
            .to_string()
            .starts_with("fileType:"));
        assert!(matches!(parse_plan("{"), Err(PlanFileError::Json(_))));
    }

    #[test]
    fn plans_the_format_cannot_hold_are_refused_on_write() {
        let mut plan = every_variant_plan();
        plan.planned_home = None;
        assert!(matches!(
            write_plan(&plan),
            Err(PlanFileError::Unrepresentable { .. })
        ));
        let mut plan = every_variant_plan();
        plan.rally[0].position.alt_frame = AltFrame::Amsl;
        assert!(matches!(
            write_plan(&plan),
            Err(PlanFileError::Unrepresentable {
                what: "a rally point",
                ..
            })
        ));
    }
}
