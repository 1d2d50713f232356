//! Trajectory pieces: the rest-to-rest [`MinJerkSegment`], the general boundary-constrained
//! [`Quintic`], and [`MinJerkPlan`], a chain of minimum-jerk segments through waypoints (seed 2,
//! section VIII) with speed, acceleration and jerk limits.
//!
//! # Minimum-jerk plans
//!
//! Seed 2 flies "a fully-constrained piecewise trajectory of minimum jerk" through its waypoints.
//! A quintic is exactly the minimum-jerk curve between two fully specified boundary states
//! (position, velocity, acceleration at both ends; Flash and Hogan 1985), so a chain of
//! [`Quintic::hermite`] segments whose boundary states match is minimum-jerk on every segment
//! and continuous in position, velocity and acceleration at every joint. [`plan_min_jerk`]
//! builds such a chain over a polyline:
//!
//! * every leg is flown **straight** (all boundary velocities of a straight segment lie along the
//!   leg and its boundary accelerations are zero, so the quintic stays on the line): a speed
//!   change `v0 -> v1` takes `T = max(1.5 |dv| / a_max, sqrt(6 |dv| / j_max))` and covers
//!   `(v0 + v1) T / 2` (its velocity is the cubic smoothstep, peak acceleration `1.5 dv / T`, peak
//!   jerk `6 dv / T^2`); between speed changes the leg is flown at constant speed;
//! * every interior corner is a **blend** quintic ([`CornerShape`]): fly-by from a point `d`
//!   before the waypoint on the incoming leg to `d` after it on the outgoing leg (the curve turns
//!   inside the corner, never over the waypoint), fly-over from the waypoint itself to a point `e`
//!   along the outgoing leg (the curve passes over the waypoint and swings outside), or a full
//!   stop at the waypoint. A blend's duration is the shortest whose speed never exceeds its boundary
//!   speed (flown at the corner speed, neither faster nor looping); its shape then no longer depends on speed (a time scaling), so its speed is the largest that
//!   keeps speed, acceleration and jerk within the limits;
//! * corner speeds then go through a backward and a forward pass so that every straight part is
//!   long enough for its speed changes, the plan starts at `start_speed_mps` and ends at rest.
//!
//! This is a chain of locally optimal segments with fixed joints, not the global minimum-jerk
//! solve over free interior velocities: the global solve lets the curve bulge off the straight
//! legs between waypoints, and the limits here hold by construction instead of by iteration.

use nalgebra::Vector3;

/// A rest-to-rest minimum-jerk (quintic) segment: `s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`,
/// with zero velocity and acceleration at both ends. Peak speed is `1.875 d / T`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinJerkSegment {
    pub from: Vector3<f64>,
    pub to: Vector3<f64>,
    pub duration_s: f64,
}

impl MinJerkSegment {
    /// The segment whose peak speed is `speed_mps`.
    pub fn with_peak_speed(from: Vector3<f64>, to: Vector3<f64>, speed_mps: f64) -> Self {
        let d = (to - from).norm();
        Self {
            from,
            to,
            duration_s: (1.875 * d / speed_mps).max(1e-3),
        }
    }

    /// Position, velocity and acceleration at `t` seconds after the start (clamped to the ends).
    pub fn sample(&self, t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let big_t = self.duration_s;
        let tau = (t / big_t).clamp(0.0, 1.0);
        let (t2, t3) = (tau * tau, tau * tau * tau);
        let s = 10.0 * t3 - 15.0 * t3 * tau + 6.0 * t3 * t2;
        let ds = (30.0 * t2 - 60.0 * t3 + 30.0 * t2 * t2) / big_t;
        let dds = (60.0 * tau - 180.0 * t2 + 120.0 * t3) / (big_t * big_t);
        let d = self.to - self.from;
        (self.from + d * s, d * ds, d * dds)
    }
}

/// A quintic `p(t) = c0 + c1 t + ... + c5 t^5` on `[0, duration_s]`, NED, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quintic {
    pub coeffs: [Vector3<f64>; 6],
    pub duration_s: f64,
}

/// Largest speed (m/s), acceleration (m/s^2) and jerk (m/s^3) norms of a curve.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Peaks {
    pub speed_mps: f64,
    pub acc_mps2: f64,
    pub jerk_mps3: f64,
    /// The fastest climb and descent (NED: up is -z), m/s.
    pub climb_mps: f64,
    pub descent_mps: f64,
}

impl Peaks {
    fn max(self, o: Self) -> Self {
        Self {
            speed_mps: self.speed_mps.max(o.speed_mps),
            acc_mps2: self.acc_mps2.max(o.acc_mps2),
            jerk_mps3: self.jerk_mps3.max(o.jerk_mps3),
            climb_mps: self.climb_mps.max(o.climb_mps),
            descent_mps: self.descent_mps.max(o.descent_mps),
        }
    }
}

/// Samples per segment when looking for peaks.
const PEAK_SAMPLES: usize = 200;

impl Quintic {
    /// The minimum-jerk quintic from `(p0, v0, a0)` to `(p1, v1, a1)` in `duration_s`.
    pub fn hermite(
        p0: Vector3<f64>,
        v0: Vector3<f64>,
        a0: Vector3<f64>,
        p1: Vector3<f64>,
        v1: Vector3<f64>,
        a1: Vector3<f64>,
        duration_s: f64,
    ) -> Self {
        let t = duration_s.max(1e-9);
        let h = p1 - p0 - v0 * t - a0 * (0.5 * t * t);
        let dv = v1 - v0 - a0 * t;
        let da = a1 - a0;
        Self {
            coeffs: [
                p0,
                v0,
                a0 * 0.5,
                (h * 10.0 - dv * (4.0 * t) + da * (0.5 * t * t)) / t.powi(3),
                (h * -15.0 + dv * (7.0 * t) - da * (t * t)) / t.powi(4),
                (h * 6.0 - dv * (3.0 * t) + da * (0.5 * t * t)) / t.powi(5),
            ],
            duration_s: t,
        }
    }

    /// Position, velocity and acceleration at `t` (clamped to the segment).
    pub fn sample(&self, t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let t = t.clamp(0.0, self.duration_s);
        let c = &self.coeffs;
        let p = c[0] + (c[1] + (c[2] + (c[3] + (c[4] + c[5] * t) * t) * t) * t) * t;
        let v = c[1] + (c[2] * 2.0 + (c[3] * 3.0 + (c[4] * 4.0 + c[5] * (5.0 * t)) * t) * t) * t;
        let a = c[2] * 2.0 + (c[3] * 6.0 + (c[4] * 12.0 + c[5] * (20.0 * t)) * t) * t;
        (p, v, a)
    }

    /// Jerk at `t` (clamped to the segment).
    pub fn jerk(&self, t: f64) -> Vector3<f64> {
        let t = t.clamp(0.0, self.duration_s);
        let c = &self.coeffs;
        c[3] * 6.0 + (c[4] * 24.0 + c[5] * (60.0 * t)) * t
    }

    /// Peak speed, acceleration and jerk, sampled. (The squares' peaks, rooted once: the same
    /// numbers, as a norm is the root of its square.)
    pub fn peaks(&self) -> Peaks {
        let mut pk = Peaks::default();
        for k in 0..=PEAK_SAMPLES {
            let t = self.duration_s * k as f64 / PEAK_SAMPLES as f64;
            let (_, v, a) = self.sample(t);
            pk = pk.max(Peaks {
                speed_mps: v.norm_squared(),
                acc_mps2: a.norm_squared(),
                jerk_mps3: self.jerk(t).norm_squared(),
                climb_mps: -v.z,
                descent_mps: v.z,
            });
        }
        Peaks {
            speed_mps: pk.speed_mps.sqrt(),
            acc_mps2: pk.acc_mps2.sqrt(),
            jerk_mps3: pk.jerk_mps3.sqrt(),
            ..pk
        }
    }
}

/// Limits a [`MinJerkPlan`] respects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanLimits {
    /// m/s^2, total (along-track and lateral).
    pub max_acc_mps2: f64,
    /// m/s^3.
    pub max_jerk_mps3: f64,
    /// Vertical speed limits a corner blend keeps, m/s (the straight legs' speeds already
    /// do): a blend over a peak or a valley swings beyond both legs' slopes.
    pub max_climb_mps: f64,
    pub max_descent_mps: f64,
}

/// How a [`MinJerkPlan`] turns at an interior waypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CornerShape {
    /// Straight on (or nearly): no blend.
    Pass,
    /// Come to rest at the waypoint.
    Stop,
    /// Blend from `anticipation_m` before the waypoint to as far after it, inside the corner.
    FlyBy { anticipation_m: f64 },
    /// Blend from the waypoint to `rejoin_m` along the outgoing leg, outside the corner.
    FlyOver { rejoin_m: f64 },
}

/// One point of the polyline a [`MinJerkPlan`] flies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanPoint {
    pub pos_ned_m: Vector3<f64>,
    /// Speed limit on the leg that ends here, m/s (> 0).
    pub leg_speed_mps: f64,
    /// Corner at this point; ignored for the last point (the plan ends at rest).
    pub corner: CornerShape,
    /// Largest speed through the corner, m/s (e.g. from the turn geometry).
    pub corner_speed_mps: f64,
}

/// What a plan segment does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SegmentKind {
    /// Straight speed change on the leg that ends at point `to_point` (index into the points).
    SpeedChange { to_point: usize },
    /// Constant speed on the leg that ends at point `to_point`.
    Cruise { to_point: usize },
    /// Turn at the point `point` (index into the plan's points).
    Blend { point: usize },
    /// A leg of a [`crate::navigation::spline`] ending at point `to_point`.
    Spline { to_point: usize },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanSegment {
    pub start_s: f64,
    pub quintic: Quintic,
    pub kind: SegmentKind,
}

/// A chain of minimum-jerk segments (see the module doc). Time 0 is the start.
#[derive(Debug, Clone, PartialEq)]
pub struct MinJerkPlan {
    segments: Vec<PlanSegment>,
    end_ned_m: Vector3<f64>,
    /// Per point: distance consumed on the incoming leg before it, and on the outgoing leg after.
    corner_extent_m: Vec<(f64, f64)>,
}

impl MinJerkPlan {
    /// A plan of these segments (each starting where the one before ends) over `points`
    /// points, with no corner blends.
    pub(crate) fn from_segments(
        segments: Vec<PlanSegment>,
        end_ned_m: Vector3<f64>,
        points: usize,
    ) -> Self {
        Self {
            segments,
            end_ned_m,
            corner_extent_m: vec![(0.0, 0.0); points],
        }
    }

    pub fn segments(&self) -> &[PlanSegment] {
        &self.segments
    }

    pub fn duration_s(&self) -> f64 {
        self.segments
            .last()
            .map_or(0.0, |s| s.start_s + s.quintic.duration_s)
    }

    /// Where the blend at point `i` starts before it and ends after it, m along the legs.
    pub fn corner_extent_m(&self, i: usize) -> (f64, f64) {
        self.corner_extent_m.get(i).copied().unwrap_or((0.0, 0.0))
    }

    /// Index of the segment flown at `t_s` (the last one after the end).
    pub fn segment_index_at(&self, t_s: f64) -> Option<usize> {
        if self.segments.is_empty() {
            return None;
        }
        let k = self.segments.partition_point(|s| s.start_s <= t_s);
        Some(k.saturating_sub(1))
    }

    /// Position, velocity, acceleration at `t_s`; at rest at the end after the plan.
    pub fn sample(&self, t_s: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        match self.segment_index_at(t_s) {
            None => (self.end_ned_m, Vector3::zeros(), Vector3::zeros()),
            Some(_) if t_s >= self.duration_s() => {
                (self.end_ned_m, Vector3::zeros(), Vector3::zeros())
            }
            Some(k) => {
                let s = &self.segments[k];
                s.quintic.sample(t_s - s.start_s)
            }
        }
    }

    /// [`Self::sample`] with the horizontal acceleration taken `lead_s` ahead (MPC_ACC_FF_LEAD:
    /// the tilt that makes it lags; the vertical is thrust and is not led). Past the end the
    /// plan is at rest, so the lead runs out at the stop.
    pub fn sample_led(&self, t_s: f64, lead_s: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (p, v, mut a) = self.sample(t_s);
        if lead_s > 0.0 {
            let (_, _, ahead) = self.sample(t_s + lead_s);
            a.x = ahead.x;
            a.y = ahead.y;
        }
        (p, v, a)
    }

    /// Peaks over the whole plan.
    pub fn peaks(&self) -> Peaks {
        self.segments
            .iter()
            .fold(Peaks::default(), |p, s| p.max(s.quintic.peaks()))
    }
}

/// Time and distance of a straight min-jerk speed change `v0 -> v1` (see the module doc).
fn speed_change(v0: f64, v1: f64, lim: &PlanLimits) -> (f64, f64) {
    let dv = (v1 - v0).abs();
    if dv < 1e-12 {
        return (0.0, 0.0);
    }
    let t = (1.5 * dv / lim.max_acc_mps2).max((6.0 * dv / lim.max_jerk_mps3).sqrt());
    (t, 0.5 * (v0 + v1) * t)
}

/// The largest `v1 <= v_max` reachable from `v0` within `s_m` (never below `min(v0, v_max)`).
fn reachable(v0: f64, s_m: f64, v_max: f64, lim: &PlanLimits) -> f64 {
    if v_max <= v0 {
        return v_max;
    }
    if speed_change(v0, v_max, lim).1 <= s_m {
        return v_max;
    }
    bisect(v0, v_max, 60, |v| speed_change(v0, v, lim).1 <= s_m).0
}

/// `iterations` halvings of `[lo, hi]` about the edge of `holds`, true at `lo` and false at
/// `hi`, kept so: the final `(lo, hi)`.
fn bisect(mut lo: f64, mut hi: f64, iterations: usize, holds: impl Fn(f64) -> bool) -> (f64, f64) {
    for _ in 0..iterations {
        let mid = 0.5 * (lo + hi);
        if holds(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (lo, hi)
}

/// A blend quintic from `(a, ua)` to `(b, ub)` (unit boundary velocities) with the shortest
/// duration whose speed never exceeds the boundary speed: the blend is flown at (at most) the
/// corner speed. Shorter blends must speed up in the middle; longer ones slow down and loop.
pub(crate) fn unit_blend(
    a: Vector3<f64>,
    ua: Vector3<f64>,
    b: Vector3<f64>,
    ub: Vector3<f64>,
    scale_m: f64,
) -> Quintic {
    let z = Vector3::zeros();
    let make = |t: f64| Quintic::hermite(a, ua, z, b, ub, z, t);
    let too_fast = |t: f64| make(t).peaks().speed_mps > 1.0 + 1e-4;
    let (mut lo, mut hi) = (0.05 * scale_m, 0.05 * scale_m);
    while too_fast(hi) && hi < 100.0 * scale_m {
        lo = hi;
        hi *= 1.5;
    }
    let (_, hi) = bisect(lo, hi, 50, too_fast);
    make(hi)
}

/// A unit-speed blend and the speed-scaled version at `speed`.
fn scaled_blend(unit: &Quintic, speed: f64) -> Quintic {
    let (a, ua, _) = unit.sample(0.0);
    let (b, ub, _) = unit.sample(unit.duration_s);
    let z = Vector3::zeros();
    let speed = speed.max(1e-6);
    Quintic::hermite(a, ua * speed, z, b, ub * speed, z, unit.duration_s / speed)
}

/// How far a blend of unit size strays at a corner from `u_in` to `u_out` (unit vectors):
/// for a fly-by blend (`anticipation_m = 1`) the distance of its closest approach to the
/// waypoint, for a fly-over blend (`rejoin_m = 1`) its largest distance beyond the outgoing leg's
/// line on the outside of the turn. Blends scale linearly with their size (see the module doc),
/// so a blend of size `k` strays `k` times this.
pub fn unit_blend_excursion_m(fly_by: bool, u_in: Vector3<f64>, u_out: Vector3<f64>) -> f64 {
    let w = Vector3::zeros();
    if fly_by {
        let q = unit_blend(w - u_in, u_in, w + u_out, u_out, 2.0);
        (0..=PEAK_SAMPLES)
            .map(|k| {
                q.sample(q.duration_s * k as f64 / PEAK_SAMPLES as f64)
                    .0
                    .norm()
            })
            .fold(f64::INFINITY, f64::min)
    } else {
        let q = unit_blend(w, u_in, w + u_out, u_out, 2.0);
        let outside = u_in - u_out * u_in.dot(&u_out);
        if outside.norm() < 1e-9 {
            return 0.0;
        }
        let n = outside.normalize();
        (0..=PEAK_SAMPLES)
            .map(|k| {
                q.sample(q.duration_s * k as f64 / PEAK_SAMPLES as f64)
                    .0
                    .dot(&n)
            })
            .fold(0.0, f64::max)
    }
}

/// Builds the plan from `start_ned_m` (moving at `start_speed_mps` towards the first point)
/// through `points`, ending at rest on the last one. Legs shorter than 1 mm are dropped.
pub fn plan_min_jerk(
    start_ned_m: Vector3<f64>,
    start_speed_mps: f64,
    points: &[PlanPoint],
    lim: &PlanLimits,
) -> MinJerkPlan {
    // The polyline without zero-length legs; the kept indices map back into `points`.
    let mut q = vec![start_ned_m];
    let mut kept: Vec<usize> = Vec::new();
    for (i, p) in points.iter().enumerate() {
        if (p.pos_ned_m - *q.last().unwrap()).norm() > 1e-3 {
            q.push(p.pos_ned_m);
            kept.push(i);
        } else if let Some(last) = kept.last_mut() {
            // A duplicate replaces its twin so that the corner is the later item's.
            *last = i;
        }
    }
    let mut corner_extent_m = vec![(0.0, 0.0); points.len()];
    let end = points.last().map_or(start_ned_m, |p| p.pos_ned_m);
    let n = kept.len();
    if n == 0 {
        return MinJerkPlan {
            segments: Vec::new(),
            end_ned_m: end,
            corner_extent_m,
        };
    }
    let len: Vec<f64> = (0..n).map(|k| (q[k + 1] - q[k]).norm()).collect();
    let dir: Vec<Vector3<f64>> = (0..n).map(|k| (q[k + 1] - q[k]) / len[k]).collect();
    let leg_speed: Vec<f64> = kept.iter().map(|&i| points[i].leg_speed_mps).collect();

    // Corners at q[1..n] (interior: k < n - 1 in leg terms; corner j sits at q[j + 1]).
    struct Blend {
        unit: Option<Quintic>,
        in_m: f64,
        out_m: f64,
        speed: f64,
    }
    let mut blends: Vec<Blend> = Vec::with_capacity(n);
    for j in 0..n {
        let last = j + 1 == n;
        let p = &points[kept[j]];
        let w = q[j + 1];
        let stop = Blend {
            unit: None,
            in_m: 0.0,
            out_m: 0.0,
            speed: 0.0,
        };
        if last {
            blends.push(stop);
            continue;
        }
        let (u_in, u_out) = (dir[j], dir[j + 1]);
        let half_in = 0.5 * len[j];
        let half_out = 0.5 * len[j + 1];
        let v_lim = p.corner_speed_mps.min(leg_speed[j]).min(leg_speed[j + 1]);
        let (unit, in_m, out_m) = match p.corner {
            CornerShape::Stop => (None, 0.0, 0.0),
            CornerShape::Pass => (None, 0.0, 0.0),
            CornerShape::FlyBy { anticipation_m } => {
                let d = anticipation_m.min(half_in).min(half_out);
                if d < 1e-3 {
                    (None, 0.0, 0.0)
                } else {
                    let (a, b) = (w - u_in * d, w + u_out * d);
                    (Some(unit_blend(a, u_in, b, u_out, 2.0 * d)), d, d)
                }
            }
            CornerShape::FlyOver { rejoin_m } => {
                let e = rejoin_m.min(half_out);
                if e < 1e-3 {
                    (None, 0.0, 0.0)
                } else {
                    let b = w + u_out * e;
                    (Some(unit_blend(w, u_in, b, u_out, 2.0 * e)), 0.0, e)
                }
            }
        };
        let speed = match (&unit, p.corner) {
            (_, CornerShape::Stop) => 0.0,
            (None, _) => {
                // Pass straight through, or a blend too small to draw: only a gentle angle may
                // be flown at speed without one.
                if u_in.dot(&u_out) > (10f64.to_radians()).cos() {
                    v_lim
                } else {
                    0.0
                }
            }
            (Some(u), _) => {
                let pk = u.peaks();
                v_lim
                    .min((lim.max_acc_mps2 / pk.acc_mps2.max(1e-12)).sqrt())
                    .min((lim.max_jerk_mps3 / pk.jerk_mps3.max(1e-12)).cbrt())
                    .min(v_lim / pk.speed_mps.max(1e-12))
                    .min(lim.max_climb_mps / pk.climb_mps.max(1e-12))
                    .min(lim.max_descent_mps / pk.descent_mps.max(1e-12))
            }
        };
        let (unit, in_m, out_m) = if speed > 1e-6 {
            (unit, in_m, out_m)
        } else {
            (None, 0.0, 0.0)
        };
        corner_extent_m[kept[j]] = (in_m, out_m);
        blends.push(Blend {
            unit,
            in_m,
            out_m,
            speed,
        });
    }
    // Straight parts and the speed passes: c[k] is the speed at the start of leg k's straight
    // part, c[k + 1] at its end.
    let straight: Vec<f64> = (0..n)
        .map(|k| {
            let out_prev = if k == 0 { 0.0 } else { blends[k - 1].out_m };
            (len[k] - out_prev - blends[k].in_m).max(0.0)
        })
        .collect();
    let mut c: Vec<f64> = std::iter::once(start_speed_mps.max(0.0))
        .chain(blends.iter().map(|b| b.speed))
        .collect();
    c[n] = 0.0;
    for k in (0..n).rev() {
        let r = reachable(c[k + 1], straight[k], leg_speed[k].max(c[k + 1]), lim);
        if k > 0 {
            c[k] = c[k].min(r);
        }
    }
    for k in 0..n {
        let r = reachable(c[k], straight[k], leg_speed[k].max(c[k]), lim);
        c[k + 1] = c[k + 1].min(r);
    }

    let mut segments = Vec::new();
    let z = Vector3::zeros();
    // Each segment starts where the one before it ends.
    let push = |segments: &mut Vec<PlanSegment>, q: Quintic, kind| {
        let start_s = segments
            .last()
            .map_or(0.0, |l: &PlanSegment| l.start_s + l.quintic.duration_s);
        segments.push(PlanSegment {
            start_s,
            quintic: q,
            kind,
        });
    };
    for k in 0..n {
        let u = dir[k];
        let out_prev = if k == 0 { 0.0 } else { blends[k - 1].out_m };
        let x = q[k] + u * out_prev;
        let s = straight[k];
        let (v_in, v_out) = (c[k], c[k + 1]);
        let speed_change_kind = SegmentKind::SpeedChange { to_point: kept[k] };
        // The fastest peak speed within the leg's limit whose speed changes fit the straight
        // part (below the entry speed after a re-plan to a lower cruise speed).
        let v_max = leg_speed[k].max(v_out);
        let fits = |vp: f64| speed_change(v_in, vp, lim).1 + speed_change(vp, v_out, lim).1 <= s;
        let lo = v_out.max(v_in.min(v_max));
        let vp = if fits(v_max) {
            v_max
        } else if fits(lo) {
            bisect(lo, v_max, 60, fits).0
        } else {
            f64::NAN
        };
        if vp.is_nan() {
            // Only after a runtime re-plan that cannot slow down in time: one direct segment.
            if s > 1e-9 && v_in + v_out > 1e-9 {
                let dur = 2.0 * s / (v_in + v_out);
                let qd = Quintic::hermite(x, u * v_in, z, x + u * s, u * v_out, z, dur);
                push(&mut segments, qd, speed_change_kind);
            }
        } else {
            let (t1, d1) = speed_change(v_in, vp, lim);
            let (t2, d2) = speed_change(vp, v_out, lim);
            let mut p = x;
            if t1 > 0.0 {
                let qa = Quintic::hermite(p, u * v_in, z, p + u * d1, u * vp, z, t1);
                push(&mut segments, qa, speed_change_kind);
                p += u * d1;
            }
            let cruise = s - d1 - d2;
            if cruise > 1e-9 && vp > 1e-9 {
                let qc = Quintic::hermite(p, u * vp, z, p + u * cruise, u * vp, z, cruise / vp);
                push(&mut segments, qc, SegmentKind::Cruise { to_point: kept[k] });
                p += u * cruise;
            }
            if t2 > 0.0 {
                let qd = Quintic::hermite(p, u * vp, z, p + u * d2, u * v_out, z, t2);
                push(&mut segments, qd, speed_change_kind);
            }
        }
        if let Some(unit) = &blends[k].unit {
            let qb = scaled_blend(unit, c[k + 1]);
            push(&mut segments, qb, SegmentKind::Blend { point: kept[k] });
        }
    }
    MinJerkPlan {
        segments,
        end_ned_m: end,
        corner_extent_m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boundary_conditions_and_peak_speed() {
        let seg =
            MinJerkSegment::with_peak_speed(Vector3::zeros(), Vector3::new(0.0, 0.0, -2.0), 1.0);
        let (p0, v0, a0) = seg.sample(0.0);
        let (p1, v1, a1) = seg.sample(seg.duration_s);
        assert_eq!(p0, Vector3::zeros());
        assert!((p1 - Vector3::new(0.0, 0.0, -2.0)).norm() < 1e-12);
        assert!(v0.norm() < 1e-12 && v1.norm() < 1e-12 && a0.norm() < 1e-12 && a1.norm() < 1e-9);
        let (_, vmid, amid) = seg.sample(seg.duration_s / 2.0);
        assert!((vmid.norm() - 1.0).abs() < 1e-12, "{}", vmid.norm());
        assert!(amid.norm() < 1e-9);
    }

    #[test]
    fn velocity_is_the_derivative_of_position() {
        let seg = MinJerkSegment::with_peak_speed(
            Vector3::new(1.0, 2.0, 3.0),
            Vector3::new(4.0, -2.0, 0.0),
            2.0,
        );
        let h = 1e-6;
        for k in 1..10 {
            let t = seg.duration_s * f64::from(k) / 10.0;
            let (pa, v, a) = seg.sample(t);
            let (pb, vb, _) = seg.sample(t + h);
            assert!(((pb - pa) / h - v).norm() < 1e-4);
            assert!(((vb - v) / h - a).norm() < 1e-3);
        }
    }

    #[test]
    fn hermite_quintic_meets_its_boundary_states() {
        let (p0, v0, a0) = (
            Vector3::new(1.0, -2.0, 3.0),
            Vector3::new(0.5, 1.0, 0.0),
            Vector3::new(0.0, -0.3, 0.2),
        );
        let (p1, v1, a1) = (
            Vector3::new(4.0, 5.0, -1.0),
            Vector3::new(-1.0, 0.0, 2.0),
            Vector3::new(0.1, 0.0, 0.0),
        );
        let q = Quintic::hermite(p0, v0, a0, p1, v1, a1, 2.5);
        let (pa, va, aa) = q.sample(0.0);
        let (pb, vb, ab) = q.sample(2.5);
        for (x, y) in [(pa, p0), (va, v0), (aa, a0), (pb, p1), (vb, v1), (ab, a1)] {
            assert!((x - y).norm() < 1e-9, "{x} vs {y}");
        }
        // Derivatives are consistent.
        let h = 1e-6;
        for k in 1..10 {
            let t = 0.25 * f64::from(k);
            let (p, v, a) = q.sample(t);
            let (p2, v2, a2) = q.sample(t + h);
            assert!(((p2 - p) / h - v).norm() < 1e-4);
            assert!(((v2 - v) / h - a).norm() < 1e-4);
            assert!(((a2 - a) / h - q.jerk(t)).norm() < 1e-3);
        }
    }

    fn square_points(corner: impl Fn(f64) -> CornerShape) -> Vec<PlanPoint> {
        let pts = [
            Vector3::new(20.0, 0.0, -10.0),
            Vector3::new(20.0, 20.0, -10.0),
            Vector3::new(0.0, 20.0, -10.0),
            Vector3::new(0.0, 0.0, -10.0),
        ];
        pts.iter()
            .map(|&p| PlanPoint {
                pos_ned_m: p,
                leg_speed_mps: 5.0,
                corner: corner(2.0),
                corner_speed_mps: f64::INFINITY,
            })
            .collect()
    }

    const LIM: PlanLimits = PlanLimits {
        max_acc_mps2: 3.0,
        max_jerk_mps3: 4.0,
        max_climb_mps: f64::INFINITY,
        max_descent_mps: f64::INFINITY,
    };

    fn shapes() -> [(&'static str, Vec<PlanPoint>); 3] {
        [
            (
                "fly-by",
                square_points(|d| CornerShape::FlyBy { anticipation_m: d }),
            ),
            (
                "fly-over",
                square_points(|e| CornerShape::FlyOver { rejoin_m: e }),
            ),
            ("stop", square_points(|_| CornerShape::Stop)),
        ]
    }

    /// Over a peak (a climb, then a steep descent), a corner blend swings beyond both legs'
    /// slopes; its speed keeps the climb and the descent within their limits, as the legs do.
    #[test]
    fn a_blend_over_a_peak_keeps_the_vertical_limits() {
        let lim = PlanLimits {
            max_climb_mps: 3.0,
            max_descent_mps: 1.5,
            ..LIM
        };
        let start = Vector3::new(0.0, 0.0, -18.0);
        let mut broke = 0;
        for corner in [
            CornerShape::FlyOver { rejoin_m: 3.0 },
            CornerShape::FlyOver { rejoin_m: 8.0 },
            CornerShape::FlyBy {
                anticipation_m: 3.0,
            },
            CornerShape::FlyBy {
                anticipation_m: 8.0,
            },
        ] {
            // Legs whose own slopes keep the limits at their speeds (6 m up over 20 m at 10 m/s
            // is 2.9 m/s up; 12 m down over 20 m at 1.5 m/s vertical is 2.9 m/s along): only the
            // blend could break them.
            let pts = [
                PlanPoint {
                    pos_ned_m: Vector3::new(20.0, 0.0, -24.0),
                    leg_speed_mps: 10.0,
                    corner,
                    corner_speed_mps: f64::INFINITY,
                },
                PlanPoint {
                    pos_ned_m: Vector3::new(40.0, 0.0, -12.0),
                    leg_speed_mps: 1.5 * (400.0f64 + 144.0).sqrt() / 12.0,
                    corner: CornerShape::Stop,
                    corner_speed_mps: f64::INFINITY,
                },
            ];
            let plan = plan_min_jerk(start, 0.0, &pts, &lim);
            let (mut up, mut down) = (0.0f64, 0.0f64);
            let n = 4000;
            for k in 0..=n {
                let v = plan.sample(plan.duration_s() * k as f64 / n as f64).1;
                up = up.max(-v.z);
                down = down.max(v.z);
            }
            assert!(
                down <= 1.5 * 1.001 && up <= 3.0 * 1.001,
                "{corner:?}: up {up}, down {down}"
            );
            let free = plan_min_jerk(start, 0.0, &pts, &LIM);
            let fastest = (0..=n)
                .map(|k| free.sample(free.duration_s() * k as f64 / n as f64).1.z)
                .fold(0.0, f64::max);
            println!("{corner:?}: down {down:.2} m/s, without the limit {fastest:.2} m/s");
            if fastest > 1.5 * 1.05 {
                broke += 1;
            }
        }
        // Without the vertical limits some of these blends do descend too fast.
        assert!(broke > 0);
    }

    #[test]
    fn plan_starts_and_ends_at_rest_and_is_continuous_at_every_joint() {
        let start = Vector3::new(0.0, 0.0, -10.0);
        for (name, pts) in shapes() {
            let plan = plan_min_jerk(start, 0.0, &pts, &LIM);
            let (p0, v0, a0) = plan.sample(0.0);
            assert!((p0 - start).norm() < 1e-9, "{name}");
            assert!(v0.norm() < 1e-9 && a0.norm() < 1e-9, "{name}");
            let end = plan.duration_s();
            let (pe, ve, ae) = plan.sample(end);
            assert!((pe - start).norm() < 1e-6, "{name}: ends on the last point");
            assert!(ve.norm() < 1e-6 && ae.norm() < 1e-6, "{name}");
            for w in plan.segments().windows(2) {
                let (a, b) = (&w[0], &w[1]);
                assert!((a.start_s + a.quintic.duration_s - b.start_s).abs() < 1e-9);
                let (pa, va, aa) = a.quintic.sample(a.quintic.duration_s);
                let (pb, vb, ab) = b.quintic.sample(0.0);
                assert!(
                    (pa - pb).norm() < 1e-6,
                    "{name}: position jump {}",
                    (pa - pb).norm()
                );
                assert!(
                    (va - vb).norm() < 1e-6,
                    "{name}: velocity jump {}",
                    (va - vb).norm()
                );
                assert!((aa - ab).norm() < 1e-6, "{name}: acceleration jump");
            }
        }
    }

    #[test]
    fn plan_respects_speed_acceleration_and_jerk_limits() {
        let start = Vector3::new(0.0, 0.0, -10.0);
        for (name, pts) in shapes() {
            let plan = plan_min_jerk(start, 0.0, &pts, &LIM);
            let pk = plan.peaks();
            println!("{name}: {:.1} s, {pk:?}", plan.duration_s());
            assert!(pk.speed_mps <= 5.0 * (1.0 + 1e-6), "{name}: {pk:?}");
            assert!(pk.acc_mps2 <= 3.0 * 1.01, "{name}: {pk:?}");
            assert!(pk.jerk_mps3 <= 4.0 * 1.01, "{name}: {pk:?}");
            // Cruise is reached on 20 m legs.
            assert!(pk.speed_mps > 4.9, "{name}: {pk:?}");
        }
        // Faster limits fly the same path sooner.
        let fast = PlanLimits {
            max_acc_mps2: 6.0,
            max_jerk_mps3: 20.0,
            ..LIM
        };
        let pts = &shapes()[0].1;
        assert!(
            plan_min_jerk(start, 0.0, pts, &fast).duration_s()
                < plan_min_jerk(start, 0.0, pts, &LIM).duration_s()
        );
    }

    #[test]
    fn straight_parts_stay_on_the_legs_and_corners_stay_within_their_size() {
        let start = Vector3::new(0.0, 0.0, -10.0);
        let poly: Vec<Vector3<f64>> = std::iter::once(start)
            .chain(shapes()[0].1.iter().map(|p| p.pos_ned_m))
            .collect();
        for (name, pts) in shapes() {
            let plan = plan_min_jerk(start, 0.0, &pts, &LIM);
            let mut worst: f64 = 0.0;
            for seg in plan.segments() {
                for k in 0..=50 {
                    let (p, _, _) = seg
                        .quintic
                        .sample(seg.quintic.duration_s * f64::from(k) / 50.0);
                    let d = super::super::track::distance_to_polyline_m(&poly, &p);
                    if matches!(seg.kind, SegmentKind::Blend { .. }) {
                        worst = worst.max(d);
                    } else {
                        assert!(d < 1e-6, "{name}: straight part {d} m off the leg");
                    }
                }
            }
            println!("{name}: largest corner excursion {worst:.2} m");
            if name != "stop" {
                assert!(worst > 0.1, "{name}: a blend turns off the corner");
            }
        }
    }

    #[test]
    fn unit_blend_excursions_scale_the_corner_to_the_acceptance_radius() {
        let u_in = Vector3::new(1.0, 0.0, 0.0);
        let u_out = Vector3::new(0.0, 1.0, 0.0);
        let by = unit_blend_excursion_m(true, u_in, u_out);
        let over = unit_blend_excursion_m(false, u_in, u_out);
        assert!(by > 0.1 && by < 1.0, "{by}");
        assert!(over > 0.1, "{over}");
        // Sized so that they stray 2 m, the plan's blends stray 2 m.
        let start = Vector3::new(0.0, 0.0, -10.0);
        let pts = square_points(|_| CornerShape::FlyBy {
            anticipation_m: 2.0 / by,
        });
        let plan = plan_min_jerk(start, 0.0, &pts, &LIM);
        let w = Vector3::new(20.0, 0.0, -10.0);
        let closest = (0..2000)
            .map(|k| (plan.sample(plan.duration_s() * f64::from(k) / 2000.0).0 - w).norm())
            .fold(f64::INFINITY, f64::min);
        assert!((closest - 2.0).abs() < 0.05, "{closest}");
        // A straight continuation strays nowhere.
        assert!(unit_blend_excursion_m(false, u_in, u_in).abs() < 1e-9);
    }
}
