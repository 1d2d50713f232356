//! Failsafes: ground-station link loss (COM_DL_LOSS_T, NAV_DLL_ACT) and geofence breach
//! (GF_ACTION against GF_MAX_HOR_DIST, GF_MAX_VER_DIST and the uploaded fence plan).
//!
//! Pure: the commander feeds the navigation state, home and the link silence (which the node
//! measures on the wall clock, as a link is), and acts on what [`Failsafes::check`] returns.
//! Each failsafe triggers once when its condition starts and reports when it clears; the mode it
//! switched to stays (as PX4: a pilot or ground station takes over again).
//!
//! Fence semantics are MAVLink's and PX4's: the vehicle must be inside every inclusion zone of
//! at least one inclusion group (QGC sends group 0) and outside every exclusion zone.

use link::geo::{Geodetic, LocalFrame};
use missions::item::{FenceItem, FenceZone, LatLon};
use nalgebra::{Vector2, Vector3};

pub use crate::vehicle::{FailsafeAction, FailsafeEvent};

/// A fence zone in the local frame (north, east), m.
#[derive(Debug, Clone, PartialEq)]
enum Zone {
    Polygon(Vec<Vector2<f64>>),
    Circle { center: Vector2<f64>, radius_m: f64 },
}

impl Zone {
    fn contains(&self, p: &Vector2<f64>) -> bool {
        match self {
            Self::Circle { center, radius_m } => (p - center).norm() <= *radius_m,
            Self::Polygon(v) => {
                // Ray casting along +east.
                let mut inside = false;
                let n = v.len();
                for i in 0..n {
                    let (a, b) = (v[i], v[(i + n - 1) % n]);
                    if (a.x > p.x) != (b.x > p.x) {
                        let east = a.y + (p.x - a.x) / (b.x - a.x) * (b.y - a.y);
                        if p.y < east {
                            inside = !inside;
                        }
                    }
                }
                inside
            }
        }
    }
}

/// The uploaded fence plan, placed in the local frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Fence {
    /// Inclusion zones by group.
    inclusion: Vec<(u8, Zone)>,
    exclusion: Vec<Zone>,
}

impl Fence {
    /// Places `items` (as uploaded: polygons as runs of `vertex_count` vertices) in `local`.
    /// Malformed polygons (fewer than 3 vertices) are skipped; the upload validated them.
    pub fn new(items: &[FenceItem], local: &LocalFrame) -> Self {
        let ne = |ll: &LatLon| {
            let p = local.to_ned(&Geodetic {
                lat_deg: ll.lat_deg,
                lon_deg: ll.lon_deg,
                alt_amsl_m: 0.0,
            });
            Vector2::new(p.x, p.y)
        };
        let mut fence = Self::default();
        let mut i = 0;
        while i < items.len() {
            match &items[i] {
                FenceItem::PolygonVertex {
                    zone, vertex_count, ..
                } => {
                    let n = usize::from(*vertex_count).max(1);
                    let verts: Vec<Vector2<f64>> = items[i..(i + n).min(items.len())]
                        .iter()
                        .filter_map(|it| match it {
                            FenceItem::PolygonVertex { position, .. } => Some(ne(position)),
                            _ => None,
                        })
                        .collect();
                    if verts.len() >= 3 {
                        fence.add(*zone, Zone::Polygon(verts));
                    }
                    i += n;
                }
                // A circle of radius 0 holds nothing: as an exclusion it excludes nothing, as
                // an inclusion it cannot hold home, and PX4 drops such a zone ("Geofence
                // invalid, doesn't contain Home position"); so is it here.
                FenceItem::Circle { radius_m, .. } if *radius_m <= 0.0 => i += 1,
                FenceItem::Circle {
                    zone,
                    center,
                    radius_m,
                } => {
                    let z = Zone::Circle {
                        center: ne(center),
                        radius_m: *radius_m,
                    };
                    fence.add(*zone, z);
                    i += 1;
                }
                FenceItem::ReturnPoint { .. } => i += 1,
            }
        }
        fence
    }

    fn add(&mut self, zone: FenceZone, z: Zone) {
        match zone {
            FenceZone::Inclusion { group } => self.inclusion.push((group, z)),
            FenceZone::Exclusion => self.exclusion.push(z),
        }
    }

    /// The first zone's outline (inclusion zones first; circles as 36-gons), north/east, m: what
    /// a viewer draws.
    pub fn first_outline(&self) -> Option<Vec<Vector2<f64>>> {
        let zone = self
            .inclusion
            .first()
            .map(|(_, z)| z)
            .or(self.exclusion.first())?;
        Some(match zone {
            Zone::Polygon(v) => v.clone(),
            Zone::Circle { center, radius_m } => circle(center, *radius_m),
        })
    }

    /// Why `p` (NED, m) breaches the fence, or `None` when it is allowed.
    pub fn breach(&self, p: &Vector3<f64>) -> Option<&'static str> {
        let ne = Vector2::new(p.x, p.y);
        if self.exclusion.iter().any(|z| z.contains(&ne)) {
            return Some("inside an exclusion zone");
        }
        if self.inclusion.is_empty() {
            return None;
        }
        let mut groups: Vec<u8> = self.inclusion.iter().map(|(g, _)| *g).collect();
        groups.sort_unstable();
        groups.dedup();
        let inside_a_group = groups.iter().any(|g| {
            self.inclusion
                .iter()
                .filter(|(zg, _)| zg == g)
                .all(|(_, z)| z.contains(&ne))
        });
        (!inside_a_group).then_some("outside the inclusion zone")
    }
}

/// Limits and actions (from the parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FailsafeParams {
    pub link_loss_s: f64,
    pub link_loss_action: FailsafeAction,
    pub fence_action: FailsafeAction,
    /// 0 = off.
    pub fence_max_horizontal_m: f64,
    /// 0 = off.
    pub fence_max_vertical_m: f64,
}

/// A breach clears after this long back inside (no flapping while a return climbs at the edge).
pub const FENCE_CLEAR_S: f64 = 3.0;

/// What [`Failsafes::check`] looks at.
#[derive(Debug, Clone, Copy)]
pub struct FailsafeInput<'a> {
    pub t_s: f64,
    /// Airborne (failsafes act only in the air).
    pub in_air: bool,
    pub pos_ned_m: Vector3<f64>,
    /// Home in the local frame.
    pub home_ned_m: Option<Vector3<f64>>,
    /// Time since any ground station was last heard (`None`: never heard, so never lost).
    pub gcs_silence_s: Option<f64>,
    pub fence: &'a Fence,
}

/// Latched state of the failsafes.
#[derive(Debug, Clone, Default)]
pub struct Failsafes {
    link_lost: bool,
    fence_breached: bool,
    /// Since when the vehicle is back inside after a breach.
    inside_since_s: Option<f64>,
}

/// One failsafe's change, if any: it starts (`active` set) with the text of `start` and ends
/// with the text of `end`.
fn latch(
    active: &mut bool,
    kind: &'static str,
    action: FailsafeAction,
    start: Option<String>,
    end: Option<&str>,
) -> Option<FailsafeEvent> {
    let (now_active, text) = match (*active, start, end) {
        (false, Some(text), _) => (true, text),
        (true, _, Some(text)) => (false, text.to_string()),
        _ => return None,
    };
    *active = now_active;
    Some(FailsafeEvent {
        kind,
        action,
        active: now_active,
        text,
    })
}

impl Failsafes {
    pub fn link_lost(&self) -> bool {
        self.link_lost
    }

    pub fn fence_breached(&self) -> bool {
        self.fence_breached
    }

    /// Starts and clears; at most one event per failsafe per call.
    pub fn check(&mut self, p: &FailsafeParams, i: &FailsafeInput<'_>) -> Vec<FailsafeEvent> {
        let act = |action: FailsafeAction| i.in_air && action != FailsafeAction::None;
        let silent = i.gcs_silence_s.filter(|s| *s >= p.link_loss_s);
        let link = latch(
            &mut self.link_lost,
            "gcs_lost",
            p.link_loss_action,
            silent.filter(|_| act(p.link_loss_action)).map(|s| {
                format!(
                    "Failsafe: no ground station for {s:.0} s (COM_DL_LOSS_T {:.0} s), {}",
                    p.link_loss_s,
                    describe(p.link_loss_action)
                )
            }),
            silent.is_none().then_some("Ground station link regained"),
        );
        let why = self.fence_breach(p, i);
        if why.is_some() {
            self.inside_since_s = None;
        }
        let inside_long_enough =
            why.is_none() && i.t_s - *self.inside_since_s.get_or_insert(i.t_s) >= FENCE_CLEAR_S;
        let fence = latch(
            &mut self.fence_breached,
            "geofence",
            p.fence_action,
            why.filter(|_| act(p.fence_action))
                .map(|why| format!("Geofence breached: {why}, {}", describe(p.fence_action))),
            inside_long_enough.then_some("Back inside the geofence"),
        );
        link.into_iter().chain(fence).collect()
    }

    fn fence_breach(&self, p: &FailsafeParams, i: &FailsafeInput<'_>) -> Option<String> {
        if let Some(home) = i.home_ned_m {
            let d = i.pos_ned_m - home;
            let horizontal = Vector2::new(d.x, d.y).norm();
            if p.fence_max_horizontal_m > 0.0 && horizontal > p.fence_max_horizontal_m {
                return Some(format!(
                    "{horizontal:.0} m from home (GF_MAX_HOR_DIST {:.0} m)",
                    p.fence_max_horizontal_m
                ));
            }
            if p.fence_max_vertical_m > 0.0 && -d.z > p.fence_max_vertical_m {
                return Some(format!(
                    "{:.0} m above home (GF_MAX_VER_DIST {:.0} m)",
                    -d.z, p.fence_max_vertical_m
                ));
            }
        }
        i.fence.breach(&i.pos_ned_m).map(str::to_string)
    }
}

/// A circle as a 36-gon, north/east, m.
pub fn circle(center: &Vector2<f64>, radius_m: f64) -> Vec<Vector2<f64>> {
    (0..36)
        .map(|i| {
            let a = f64::from(i) * std::f64::consts::TAU / 36.0;
            center + radius_m * Vector2::new(a.cos(), a.sin())
        })
        .collect()
}

fn describe(a: FailsafeAction) -> &'static str {
    match a {
        FailsafeAction::None => "no action",
        FailsafeAction::Warn => "warning only",
        FailsafeAction::Hold => "holding position",
        FailsafeAction::Return => "returning to launch",
        FailsafeAction::Land => "landing",
        FailsafeAction::Terminate => "terminating (motors off)",
        FailsafeAction::Pilot => "handing over to the sticks",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn local() -> LocalFrame {
        LocalFrame::new(Geodetic {
            lat_deg: 47.0,
            lon_deg: 8.0,
            alt_amsl_m: 400.0,
        })
    }

    /// `LatLon` of a point `north`, `east` metres from the local origin.
    fn at(north: f64, east: f64) -> LatLon {
        let l = local();
        let g = l.to_geodetic(&Vector3::new(north, east, 0.0));
        LatLon {
            lat_deg: g.lat_deg,
            lon_deg: g.lon_deg,
        }
    }

    fn square(zone: FenceZone, half: f64, c: (f64, f64)) -> Vec<FenceItem> {
        [(-1.0, -1.0), (-1.0, 1.0), (1.0, 1.0), (1.0, -1.0)]
            .iter()
            .map(|(n, e)| FenceItem::PolygonVertex {
                zone,
                vertex_count: 4,
                position: at(c.0 + n * half, c.1 + e * half),
            })
            .collect()
    }

    fn params() -> FailsafeParams {
        FailsafeParams {
            link_loss_s: 10.0,
            link_loss_action: FailsafeAction::Return,
            fence_action: FailsafeAction::Hold,
            fence_max_horizontal_m: 0.0,
            fence_max_vertical_m: 0.0,
        }
    }

    fn input(fence: &Fence, pos: Vector3<f64>, silence: Option<f64>) -> FailsafeInput<'_> {
        FailsafeInput {
            t_s: 0.0,
            in_air: true,
            pos_ned_m: pos,
            home_ned_m: Some(Vector3::zeros()),
            gcs_silence_s: silence,
            fence,
        }
    }

    #[test]
    fn polygon_and_circle_zones_decide_inside_and_outside() {
        let mut items = square(FenceZone::Inclusion { group: 0 }, 50.0, (0.0, 0.0));
        items.push(FenceItem::Circle {
            zone: FenceZone::Exclusion,
            center: at(20.0, 20.0),
            radius_m: 5.0,
        });
        let f = Fence::new(&items, &local());
        assert_eq!(f.breach(&Vector3::new(0.0, 0.0, -10.0)), None);
        assert_eq!(f.breach(&Vector3::new(49.0, -49.0, -10.0)), None);
        assert!(f.breach(&Vector3::new(51.0, 0.0, -10.0)).is_some());
        assert!(f.breach(&Vector3::new(0.0, -51.0, -10.0)).is_some());
        assert_eq!(
            f.breach(&Vector3::new(21.0, 19.0, -10.0)),
            Some("inside an exclusion zone")
        );
    }

    #[test]
    fn inclusion_groups_need_all_zones_of_one_group() {
        let mut items = square(FenceZone::Inclusion { group: 0 }, 10.0, (0.0, 0.0));
        items.extend(square(FenceZone::Inclusion { group: 0 }, 10.0, (15.0, 0.0)));
        items.extend(square(
            FenceZone::Inclusion { group: 1 },
            10.0,
            (100.0, 0.0),
        ));
        let f = Fence::new(&items, &local());
        // In the overlap of group 0's two squares, and in group 1's square: allowed.
        assert_eq!(f.breach(&Vector3::new(7.0, 0.0, 0.0)), None);
        assert_eq!(f.breach(&Vector3::new(100.0, 0.0, 0.0)), None);
        // In only one square of group 0: not allowed.
        assert!(f.breach(&Vector3::new(-5.0, 0.0, 0.0)).is_some());
    }

    #[test]
    fn link_loss_triggers_once_after_the_timeout_and_clears_when_heard_again() {
        let (p, f, pos) = (params(), Fence::default(), Vector3::new(0.0, 0.0, -5.0));
        let mut s = Failsafes::default();
        assert!(s.check(&p, &input(&f, pos, None)).is_empty(), "never heard");
        assert!(s.check(&p, &input(&f, pos, Some(9.9))).is_empty());
        let e = s.check(&p, &input(&f, pos, Some(10.0)));
        assert_eq!(e.len(), 1);
        assert_eq!(
            (e[0].kind, e[0].action, e[0].active),
            ("gcs_lost", FailsafeAction::Return, true)
        );
        assert!(s.check(&p, &input(&f, pos, Some(20.0))).is_empty(), "once");
        let e = s.check(&p, &input(&f, pos, Some(0.1)));
        assert_eq!((e[0].kind, e[0].active), ("gcs_lost", false));
        // NAV_DLL_ACT 0: nothing, and on the ground nothing either.
        let off = FailsafeParams {
            link_loss_action: FailsafeAction::None,
            ..p
        };
        assert!(s.check(&off, &input(&f, pos, Some(60.0))).is_empty());
        let mut ground = input(&f, pos, Some(60.0));
        ground.in_air = false;
        assert!(Failsafes::default().check(&p, &ground).is_empty());
    }

    #[test]
    fn circles_of_radius_zero_hold_nothing_and_are_ignored() {
        let local = LocalFrame::new(Geodetic {
            lat_deg: 47.0,
            lon_deg: 8.0,
            alt_amsl_m: 400.0,
        });
        let centre = LatLon {
            lat_deg: 47.0,
            lon_deg: 8.0,
        };
        for zone in [FenceZone::Inclusion { group: 0 }, FenceZone::Exclusion] {
            let fence = Fence::new(
                &[FenceItem::Circle {
                    zone,
                    center: centre,
                    radius_m: 0.0,
                }],
                &local,
            );
            assert_eq!(fence, Fence::default(), "{zone:?}");
            assert_eq!(fence.breach(&Vector3::new(5.0, 0.0, -3.0)), None);
        }
    }

    #[test]
    fn distance_limits_from_home_breach_the_fence() {
        let p = FailsafeParams {
            fence_max_horizontal_m: 30.0,
            fence_max_vertical_m: 20.0,
            ..params()
        };
        let f = Fence::default();
        let mut s = Failsafes::default();
        assert!(s
            .check(&p, &input(&f, Vector3::new(20.0, 20.0, -19.0), None))
            .is_empty());
        let e = s.check(&p, &input(&f, Vector3::new(25.0, 20.0, -5.0), None));
        assert_eq!((e[0].kind, e[0].action), ("geofence", FailsafeAction::Hold));
        assert!(e[0].text.contains("GF_MAX_HOR_DIST"), "{}", e[0].text);
        let inside = Vector3::new(0.0, 0.0, -5.0);
        assert!(
            s.check(&p, &input(&f, inside, None)).is_empty(),
            "not yet cleared"
        );
        let mut later = input(&f, inside, None);
        later.t_s = FENCE_CLEAR_S;
        let e = s.check(&p, &later);
        assert_eq!((e[0].kind, e[0].active), ("geofence", false));
        let e = s.check(&p, &input(&f, Vector3::new(0.0, 0.0, -21.0), None));
        assert!(e[0].text.contains("GF_MAX_VER_DIST"), "{}", e[0].text);
    }
}
