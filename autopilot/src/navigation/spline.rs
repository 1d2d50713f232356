//! The globally minimum-jerk spline through waypoints: seed 2 section VIII's "fully-constrained
//! piecewise trajectory of minimum jerk", for routes planned through obstacles (where the
//! trajectory check, [`super::planning::check_trajectory`], keeps it clear of the map).
//!
//! * **Shape.** One quintic per leg, through every waypoint. The velocity and acceleration at
//!   each interior waypoint are free and chosen to minimise the integral of the squared jerk over
//!   the whole path (the optimum is continuous in jerk and snap too); the start has the given
//!   velocity and no acceleration, the end and every `stop` waypoint are at rest. Unlike
//!   [`super::trajectory::plan_min_jerk`] (straight legs and corner blends inside the acceptance
//!   radius) the curve leaves the straight legs between waypoints and keeps its speed through
//!   corners: it is only safe where a check against the obstacles follows.
//! * **Time.** Each leg's duration starts from its length over its speed limit; all durations
//!   are then stretched together until the worst leg meets its limits (horizontal speed within
//!   the leg's, vertical within climb and descent, acceleration and jerk norms within
//!   [`SplineLimits`], on samples), and then each leg is shortened in turn while every limit
//!   still holds: the time only ever goes down from a plan that flies within the limits.
//! * **Solve.** The cost is quadratic in the knot states; its Hessian (3 states per knot, one
//!   6 x 6 block per leg) is shared by the three axes, so one Cholesky factorisation of the free
//!   states' block per time allocation solves all three.
//!
//! Pure: NED metres and seconds in, a [`MinJerkPlan`] out.

use nalgebra::{DMatrix, Matrix3, SMatrix, Vector3};

use super::trajectory::{MinJerkPlan, PlanSegment, Quintic, SegmentKind};

/// One waypoint of a spline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplinePoint {
    pub pos_ned_m: Vector3<f64>,
    /// Horizontal speed limit on the leg that ends here, m/s (> 0).
    pub leg_speed_mps: f64,
    /// Come to rest here (the last point always does).
    pub stop: bool,
}

/// Limits a spline respects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplineLimits {
    /// Norm of the acceleration, m/s^2.
    pub max_acc_mps2: f64,
    /// Norm of the jerk, m/s^3.
    pub max_jerk_mps3: f64,
    pub max_climb_mps: f64,
    pub max_descent_mps: f64,
}

/// Rounds of the uniform stretch.
const STRETCH_ROUNDS: usize = 30;
/// The leg-by-leg shortening: factors tried, and rounds over the legs per factor.
const SHRINK_STEPS: [f64; 2] = [0.85, 0.95];
const SHRINK_ROUNDS: usize = 4;
/// Samples per leg when measuring its peaks.
const SAMPLES: usize = 48;
/// The limits are aimed at this fraction of themselves (the samples may miss a peak between
/// them by a little).
const AIM: f64 = 0.98;
/// Legs longer than this are flown in pieces, m ...
const PIECE_M: f64 = 1.5;
/// ... at most this many.
const MAX_PIECES: f64 = 4.0;
/// Shortest leg duration, s.
const MIN_LEG_S: f64 = 0.02;

/// The quintic's coefficients `c3, c4, c5` as rows acting on `[p0, v0, a0, p1, v1, a1]` (one
/// axis), for a leg of duration `t` (the same formula as [`Quintic::hermite`]).
fn coefficient_map(t: f64) -> SMatrix<f64, 3, 6> {
    let h = [-1.0, -t, -0.5 * t * t, 1.0, 0.0, 0.0];
    let dv = [0.0, -1.0, -t, 0.0, 1.0, 0.0];
    let da = [0.0, 0.0, -1.0, 0.0, 0.0, 1.0];
    let rows = [
        (10.0, -4.0 * t, 0.5 * t * t, t.powi(3)),
        (-15.0, 7.0 * t, -t * t, t.powi(4)),
        (6.0, -3.0 * t, 0.5 * t * t, t.powi(5)),
    ];
    let mut m = SMatrix::<f64, 3, 6>::zeros();
    for (r, (kh, kv, ka, div)) in rows.iter().enumerate() {
        for c in 0..6 {
            m[(r, c)] = (kh * h[c] + kv * dv[c] + ka * da[c]) / div;
        }
    }
    m
}

/// The leg's jerk cost `integral of |jerk|^2 dt` as a quadratic form in its boundary states.
fn leg_hessian(t: f64) -> SMatrix<f64, 6, 6> {
    // jerk = 6 c3 + 24 c4 t + 60 c5 t^2.
    let q = Matrix3::new(
        36.0 * t,
        72.0 * t * t,
        120.0 * t.powi(3),
        72.0 * t * t,
        192.0 * t.powi(3),
        360.0 * t.powi(4),
        120.0 * t.powi(3),
        360.0 * t.powi(4),
        720.0 * t.powi(5),
    );
    let l = coefficient_map(t);
    l.transpose() * q * l
}

/// How far apart two free states a leg couples can be among the free states (a knot's
/// velocity and the next knot's acceleration): the band of the free block.
const KNOT_BAND: usize = 3;

/// Knot states (velocity, acceleration per knot) minimising the jerk over legs of `durations`:
/// the free states' block assembled and factorised in band storage, O(n) (the dense assembly,
/// [`solve_knots_dense`], cost O(n^2) per time allocation and was most of a planned route's
/// time: the time allocation solves it once per trial); the dense solve if the band's
/// factorisation fails (not expected: the block is positive definite).
fn solve_knots(
    q: &[Vector3<f64>],
    free: &[bool],
    start_vel: Vector3<f64>,
    start_acc: Vector3<f64>,
    durations: &[f64],
) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    const NONE: usize = usize::MAX;
    let n = durations.len();
    // Each state's place among the free ones (velocity, then acceleration, per free knot).
    let mut place = vec![NONE; 3 * (n + 1)];
    let mut nf = 0;
    for k in 0..=n {
        if free[k] {
            place[3 * k + 1] = nf;
            place[3 * k + 2] = nf + 1;
            nf += 2;
        }
    }
    let mut vel = vec![Vector3::zeros(); n + 1];
    let mut acc = vec![Vector3::zeros(); n + 1];
    vel[0] = start_vel;
    acc[0] = start_acc;
    if nf == 0 {
        return (vel, acc);
    }
    // Known states: every position, the start's velocity and acceleration, rest elsewhere.
    let known = |state: usize| -> Vector3<f64> {
        let k = state / 3;
        match (state % 3, k) {
            (0, _) => q[k],
            (1, 0) => start_vel,
            (2, 0) => start_acc,
            _ => Vector3::zeros(),
        }
    };
    // Lower band: a[r][d] is the block's entry (r, r - d).
    let mut a = vec![[0.0f64; KNOT_BAND + 1]; nf];
    let mut rhs = vec![Vector3::zeros(); nf];
    for (i, &t) in durations.iter().enumerate() {
        let hl = leg_hessian(t);
        for r in 0..6 {
            let pr = place[3 * i + r];
            if pr == NONE {
                continue;
            }
            for c in 0..6 {
                let pc = place[3 * i + c];
                if pc == NONE {
                    rhs[pr] -= known(3 * i + c) * hl[(r, c)];
                } else if pc <= pr {
                    a[pr][pr - pc] += hl[(r, c)];
                }
            }
        }
    }
    let Some(x) = solve_band_spd(&a, &rhs) else {
        return solve_knots_dense(q, free, start_vel, start_acc, durations);
    };
    for k in 0..=n {
        if free[k] {
            vel[k] = x[place[3 * k + 1]];
            acc[k] = x[place[3 * k + 2]];
        }
    }
    (vel, acc)
}

/// Solves `a x = rhs` for a symmetric positive definite `a` given by its lower band
/// (`a[r][d]` = entry (r, r - d), d up to [`KNOT_BAND`]), three right-hand sides at once;
/// `None` if `a` is not positive definite.
fn solve_band_spd(a: &[[f64; KNOT_BAND + 1]], rhs: &[Vector3<f64>]) -> Option<Vec<Vector3<f64>>> {
    let n = a.len();
    let b = KNOT_BAND;
    // l[i][d] = L(i, i - d).
    let mut l = vec![[0.0f64; KNOT_BAND + 1]; n];
    for j in 0..n {
        let lo = j.saturating_sub(b);
        let mut d = a[j][0];
        for k in lo..j {
            d -= l[j][j - k] * l[j][j - k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        let d = d.sqrt();
        l[j][0] = d;
        for i in j + 1..=(j + b).min(n - 1) {
            let mut s = a[i][i - j];
            for k in i.saturating_sub(b)..j {
                s -= l[i][i - k] * l[j][j - k];
            }
            l[i][i - j] = s / d;
        }
    }
    let mut x = rhs.to_vec();
    for i in 0..n {
        let mut s = x[i];
        for k in i.saturating_sub(b)..i {
            s -= x[k] * l[i][i - k];
        }
        x[i] = s / l[i][0];
    }
    for i in (0..n).rev() {
        let mut s = x[i];
        for k in i + 1..=(i + b).min(n - 1) {
            s -= x[k] * l[k][k - i];
        }
        x[i] = s / l[i][0];
    }
    Some(x)
}

/// [`solve_knots`] on dense matrices: its fallback, and what the band version is checked
/// against.
fn solve_knots_dense(
    q: &[Vector3<f64>],
    free: &[bool],
    start_vel: Vector3<f64>,
    start_acc: Vector3<f64>,
    durations: &[f64],
) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    let n = durations.len();
    let dim = 3 * (n + 1);
    let mut h = DMatrix::<f64>::zeros(dim, dim);
    for (i, &t) in durations.iter().enumerate() {
        let hl = leg_hessian(t);
        for r in 0..6 {
            for c in 0..6 {
                h[(3 * i + r, 3 * i + c)] += hl[(r, c)];
            }
        }
    }
    // Known states: every position, the start's velocity and acceleration, rest elsewhere
    // unless free.
    let mut known = DMatrix::<f64>::zeros(dim, 3);
    let mut is_free = vec![false; dim];
    for k in 0..=n {
        for a in 0..3 {
            known[(3 * k, a)] = q[k][a];
            if k == 0 {
                known[(1, a)] = start_vel[a];
                known[(2, a)] = start_acc[a];
            }
        }
        if free[k] {
            is_free[3 * k + 1] = true;
            is_free[3 * k + 2] = true;
        }
    }
    let fi: Vec<usize> = (0..dim).filter(|&i| is_free[i]).collect();
    let ki: Vec<usize> = (0..dim).filter(|&i| !is_free[i]).collect();
    let mut vel = vec![Vector3::zeros(); n + 1];
    let mut acc = vec![Vector3::zeros(); n + 1];
    vel[0] = start_vel;
    acc[0] = start_acc;
    if !fi.is_empty() {
        let hff = DMatrix::from_fn(fi.len(), fi.len(), |r, c| h[(fi[r], fi[c])]);
        let hfk = DMatrix::from_fn(fi.len(), ki.len(), |r, c| h[(fi[r], ki[c])]);
        let xk = DMatrix::from_fn(ki.len(), 3, |r, c| known[(ki[r], c)]);
        let rhs = -(hfk * xk);
        // The legs couple neighbouring knots only: the system is banded (a knot's velocity
        // reaches the next one's acceleration, 3 places on), so its Cholesky factor is too.
        let x = match solve_banded_spd(&hff, &rhs) {
            Some(x) => x,
            None => hff.lu().solve(&rhs).unwrap_or_else(|| rhs * 0.0),
        };
        for (r, &i) in fi.iter().enumerate() {
            let k = i / 3;
            let v = Vector3::new(x[(r, 0)], x[(r, 1)], x[(r, 2)]);
            if i % 3 == 1 {
                vel[k] = v;
            } else {
                acc[k] = v;
            }
        }
    }
    (vel, acc)
}

/// Solves `a x = rhs` for a symmetric positive definite `a` by a Cholesky factorisation kept
/// within `a`'s band (the widest distance of a non-zero from the diagonal): O(n b^2) instead of
/// O(n^3). `None` if `a` is not positive definite.
fn solve_banded_spd(a: &DMatrix<f64>, rhs: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let mut band = 0;
    for r in 0..n {
        for c in 0..r {
            if a[(r, c)] != 0.0 {
                band = band.max(r - c);
                break;
            }
        }
    }
    // Lower factor, row r holding columns r - band ..= r.
    let mut l = DMatrix::<f64>::zeros(n, n);
    for j in 0..n {
        let lo = j.saturating_sub(band);
        let mut d = a[(j, j)];
        for k in lo..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        let d = d.sqrt();
        l[(j, j)] = d;
        for i in j + 1..=(j + band).min(n - 1) {
            let mut s = a[(i, j)];
            for k in i.saturating_sub(band)..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s / d;
        }
    }
    let mut x = rhs.clone();
    for c in 0..x.ncols() {
        for i in 0..n {
            let mut s = x[(i, c)];
            for k in i.saturating_sub(band)..i {
                s -= l[(i, k)] * x[(k, c)];
            }
            x[(i, c)] = s / l[(i, i)];
        }
        for i in (0..n).rev() {
            let mut s = x[(i, c)];
            for k in i + 1..=(i + band).min(n - 1) {
                s -= l[(k, i)] * x[(k, c)];
            }
            x[(i, c)] = s / l[(i, i)];
        }
    }
    Some(x)
}

/// How far over its limits leg `i` goes: the largest of the speed ratios, the square root of
/// the acceleration ratio and the cube root of the jerk ratio (a leg stretched by that factor in
/// time, all else equal, meets them).
fn excess(qn: &Quintic, leg_speed: f64, lim: &SplineLimits) -> f64 {
    // The peaks (of the squares) first, the roots once: every ratio is a non-decreasing function
    // of its peak, so this is the largest of the per-sample ratios without a square and a cube
    // root per sample (the cube root was 40 % of over_under's planning, then `hypot` 25 %; the
    // horizontal speed is now the root of its square, not `hypot`, within an ulp).
    let (mut speed2, mut up, mut down, mut acc2, mut jerk2) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for s in 0..=SAMPLES {
        let t = qn.duration_s * s as f64 / SAMPLES as f64;
        let (_, v, a) = qn.sample(t);
        let j = qn.jerk(t);
        speed2 = speed2.max(v.x * v.x + v.y * v.y);
        up = up.max((-v.z).max(0.0));
        down = down.max(v.z.max(0.0));
        acc2 = acc2.max(a.norm_squared());
        jerk2 = jerk2.max(j.norm_squared());
    }
    let r = (speed2.sqrt() / leg_speed)
        .max(up / lim.max_climb_mps)
        .max(down / lim.max_descent_mps)
        .max((acc2.sqrt() / lim.max_acc_mps2).sqrt())
        .max((jerk2.sqrt() / lim.max_jerk_mps3).cbrt());
    r / AIM
}

/// Leg durations from a speed profile along the knots: each leg's speed limit (horizontal, and
/// vertical within climb and descent), slower through a knot the sharper it turns, at rest at
/// stops and the end, with speed changes at half the acceleration limit (the rest is left for
/// the turns) and a jerk-limited start from rest; each leg then takes its length over its
/// mean speed.
fn first_guess(
    q: &[Vector3<f64>],
    speed: &[f64],
    stop: &[bool],
    start_speed: f64,
    lim: &SplineLimits,
) -> Vec<f64> {
    let n = speed.len();
    let len: Vec<f64> = (0..n).map(|i| (q[i + 1] - q[i]).norm()).collect();
    let leg_limit: Vec<f64> = (0..n)
        .map(|i| {
            let d = q[i + 1] - q[i];
            let u = d / len[i].max(1e-9);
            let mut v = speed[i] / u.x.hypot(u.y).max(1e-9);
            if u.z < -1e-9 {
                v = v.min(lim.max_climb_mps / -u.z);
            } else if u.z > 1e-9 {
                v = v.min(lim.max_descent_mps / u.z);
            }
            v
        })
        .collect();
    // Knot speeds: v[k] at knot k (0: the start, n: the end).
    let mut v = vec![0.0; n + 1];
    v[0] = start_speed;
    for k in 1..n {
        if stop[k] {
            continue;
        }
        let u_in = (q[k] - q[k - 1]) / len[k - 1].max(1e-9);
        let u_out = (q[k + 1] - q[k]) / len[k].max(1e-9);
        let c = u_in.dot(&u_out).clamp(-1.0, 1.0);
        // A turn of angle theta flown on a radius of about the shorter leg's half.
        let turn = c.acos();
        let radius = 0.5 * len[k - 1].min(len[k]) / (0.5 * turn).tan().max(1e-9);
        v[k] = leg_limit[k - 1]
            .min(leg_limit[k])
            .min((lim.max_acc_mps2 * radius).sqrt());
    }
    let a = 0.5 * lim.max_acc_mps2;
    for k in (0..n).rev() {
        v[k] = v[k].min((v[k + 1] * v[k + 1] + 2.0 * a * len[k]).sqrt());
    }
    for k in 0..n {
        v[k + 1] = v[k + 1].min((v[k] * v[k] + 2.0 * a * len[k]).sqrt());
    }
    (0..n)
        .map(|i| {
            let mean = 0.5 * (v[i] + v[i + 1]);
            let cruise = len[i] / mean.max(1e-6).min(leg_limit[i]);
            // From or to rest: a jerk-limited start covers d in at least cbrt(6 d / j).
            let jerk = if v[i].min(v[i + 1]) < 1e-6 {
                (6.0 * len[i] / lim.max_jerk_mps3).cbrt()
            } else {
                0.0
            };
            cruise.max(jerk).max(MIN_LEG_S)
        })
        .collect()
}

/// The legs' quintics for the knot states.
fn legs(
    q: &[Vector3<f64>],
    vel: &[Vector3<f64>],
    acc: &[Vector3<f64>],
    durations: &[f64],
) -> Vec<Quintic> {
    durations
        .iter()
        .enumerate()
        .map(|(i, &t)| Quintic::hermite(q[i], vel[i], acc[i], q[i + 1], vel[i + 1], acc[i + 1], t))
        .collect()
}

/// The spline from `start_ned_m` (moving at `start_vel_ned_mps`, accelerating at
/// `start_acc_ned_mps2`) through `points`, ending at rest on the last. Legs shorter than 1 mm are dropped; segment `k` of the plan is
/// [`SegmentKind::Spline`] with `to_point` the index of its end in `points`.
pub fn plan_spline(
    start_ned_m: Vector3<f64>,
    start_vel_ned_mps: Vector3<f64>,
    start_acc_ned_mps2: Vector3<f64>,
    points: &[SplinePoint],
    lim: &SplineLimits,
) -> MinJerkPlan {
    let mut q = vec![start_ned_m];
    let mut kept: Vec<usize> = Vec::new();
    for (i, p) in points.iter().enumerate() {
        if (p.pos_ned_m - *q.last().expect("start")).norm() > 1e-3 {
            q.push(p.pos_ned_m);
            kept.push(i);
        } else if let Some(last) = kept.last_mut() {
            *last = i;
        }
    }
    let end = points.last().map_or(start_ned_m, |p| p.pos_ned_m);
    if kept.is_empty() {
        return MinJerkPlan::from_segments(Vec::new(), end, points.len());
    }
    // Long legs in pieces: one quintic cannot speed up, cruise and slow down, and the knots
    // between keep the curve near the leg.
    let mut knots = vec![start_ned_m];
    let mut leg_of: Vec<usize> = Vec::new();
    let mut knot_stop = vec![false];
    for (k, &i) in kept.iter().enumerate() {
        let (a, b) = (q[k], q[k + 1]);
        let pieces = ((b - a).norm() / PIECE_M).ceil().clamp(1.0, MAX_PIECES) as usize;
        for s in 1..=pieces {
            knots.push(a + (b - a) * (s as f64 / pieces as f64));
            leg_of.push(i);
            knot_stop.push(s == pieces && points[i].stop);
        }
    }
    let q = knots;
    let kept = leg_of;
    let n = kept.len();
    let speed: Vec<f64> = kept
        .iter()
        .map(|&i| points[i].leg_speed_mps.max(1e-3))
        .collect();
    let free: Vec<bool> = (0..=n).map(|k| k > 0 && k < n && !knot_stop[k]).collect();
    let mut durations = first_guess(&q, &speed, &knot_stop, start_vel_ned_mps.norm(), lim);
    let mut free = free;
    let build = |free: &[bool], durations: &[f64]| {
        let (vel, acc) = solve_knots(&q, free, start_vel_ned_mps, start_acc_ned_mps2, durations);
        legs(&q, &vel, &acc, durations)
    };
    let worst = |quintics: &[Quintic]| {
        quintics
            .iter()
            .enumerate()
            .map(|(i, qn)| excess(qn, speed[i], lim))
            .fold(0.0, f64::max)
    };
    // Whether every leg keeps its limits, looked at from leg `i` outwards (a trial shortens
    // leg `i`: it and its neighbours are the likeliest to break one, and the first that does
    // decides): the same answer as `worst(..) <= 1.0`, mostly sooner.
    let within_limits_from = |quintics: &[Quintic], i: usize| {
        let m = quintics.len();
        let ok = |k: usize| excess(&quintics[k], speed[k], lim) <= 1.0;
        (0..m).all(|d| (d > i || ok(i - d)) && (d == 0 || i + d >= m || ok(i + d)))
    };
    // All legs stretched (or shrunk) together until the worst meets its limit: with the start
    // and the end at rest this is a time scaling, exact in one step; a moving start takes a few.
    let mut quintics = build(&free, &durations);
    for _ in 0..STRETCH_ROUNDS {
        let r = worst(&quintics);
        if r.is_finite() && (0.999..=1.0).contains(&r) {
            break;
        }
        let f = if r.is_finite() { r.max(0.5) } else { 2.0 };
        for d in durations.iter_mut() {
            *d = (*d * if r > 1.0 { f.max(1.001) } else { f }).max(MIN_LEG_S);
        }
        quintics = build(&free, &durations);
    }
    // A solve that went wrong (not expected): every point a stop, each leg its own quintic.
    if !worst(&quintics).is_finite() {
        free = vec![false; n + 1];
        durations = first_guess(
            &q,
            &speed,
            &vec![true; n + 1],
            start_vel_ned_mps.norm(),
            lim,
        );
        quintics = build(&free, &durations);
        for _ in 0..STRETCH_ROUNDS {
            let r = worst(&quintics);
            if !(r.is_finite() && r > 1.0) {
                break;
            }
            for d in durations.iter_mut() {
                *d *= r.max(1.001);
            }
            quintics = build(&free, &durations);
        }
    }
    // Then leg by leg: a leg is shortened while every limit still holds (each trial re-solves
    // the knots, so its neighbours adapt), in coarser then finer steps.
    if worst(&quintics) <= 1.0 {
        for step in SHRINK_STEPS {
            for _ in 0..SHRINK_ROUNDS {
                let mut shrunk = false;
                for i in 0..n {
                    let keep = durations[i];
                    if keep * step < MIN_LEG_S {
                        continue;
                    }
                    durations[i] = keep * step;
                    let trial = build(&free, &durations);
                    if within_limits_from(&trial, i) {
                        quintics = trial;
                        shrunk = true;
                    } else {
                        durations[i] = keep;
                    }
                }
                if !shrunk {
                    break;
                }
            }
        }
    }
    let mut segments = Vec::with_capacity(n);
    let mut t = 0.0;
    for (k, qn) in quintics.into_iter().enumerate() {
        let duration = qn.duration_s;
        segments.push(PlanSegment {
            start_s: t,
            quintic: qn,
            kind: SegmentKind::Spline { to_point: kept[k] },
        });
        t += duration;
    }
    MinJerkPlan::from_segments(segments, end, points.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIM: SplineLimits = SplineLimits {
        max_acc_mps2: 3.0,
        max_jerk_mps3: 10.0,
        max_climb_mps: 2.0,
        max_descent_mps: 1.0,
    };

    /// The banded solve agrees with a dense Cholesky on banded SPD systems of several widths
    /// (B B^T + I with B lower-banded), and refuses a matrix that is not positive definite.
    #[test]
    fn the_banded_solve_matches_the_dense_one() {
        for (n, band) in [(1, 0), (7, 1), (40, 3), (61, 5)] {
            let b = DMatrix::from_fn(n, n, |r, c| {
                if c <= r && r - c <= band {
                    ((r * 7 + c * 3) as f64).sin() + if r == c { 2.0 } else { 0.0 }
                } else {
                    0.0
                }
            });
            let a = &b * b.transpose() + DMatrix::identity(n, n);
            let rhs = DMatrix::from_fn(n, 3, |r, c| ((r + 5 * c) as f64).cos());
            let x = solve_banded_spd(&a, &rhs).unwrap();
            let dense = a.clone().cholesky().unwrap().solve(&rhs);
            assert!((&x - &dense).abs().max() < 1e-9, "n {n} band {band}");
            assert!((&a * &x - &rhs).abs().max() < 1e-9);
        }
        let indefinite = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(solve_banded_spd(&indefinite, &DMatrix::zeros(2, 1)).is_none());
    }

    /// The band assembly and solve give the dense solve's knot states, with stops, a moving
    /// start and uneven durations.
    #[test]
    fn the_band_knot_solve_matches_the_dense_one() {
        for n in [1usize, 2, 5, 17, 60] {
            let q: Vec<Vector3<f64>> = (0..=n)
                .map(|k| {
                    let k = k as f64;
                    Vector3::new(1.3 * k, (0.7 * k).sin() * 2.0, -1.0 - (0.3 * k).cos())
                })
                .collect();
            let free: Vec<bool> = (0..=n).map(|k| k > 0 && k < n && k % 7 != 3).collect();
            let durations: Vec<f64> = (0..n).map(|i| 0.4 + 0.3 * ((i * 5 % 11) as f64)).collect();
            let (v0, a0) = (Vector3::new(0.5, -0.2, 0.1), Vector3::new(0.0, 0.3, 0.0));
            let (vb, ab) = solve_knots(&q, &free, v0, a0, &durations);
            let (vd, ad) = solve_knots_dense(&q, &free, v0, a0, &durations);
            for k in 0..=n {
                assert!(
                    (vb[k] - vd[k]).norm() < 1e-9 * (1.0 + vd[k].norm()),
                    "n {n} v{k}"
                );
                assert!(
                    (ab[k] - ad[k]).norm() < 1e-9 * (1.0 + ad[k].norm()),
                    "n {n} a{k}"
                );
            }
        }
    }

    fn pt(n: f64, e: f64, d: f64) -> SplinePoint {
        SplinePoint {
            pos_ned_m: Vector3::new(n, e, d),
            leg_speed_mps: 3.0,
            stop: false,
        }
    }

    fn zigzag() -> Vec<SplinePoint> {
        vec![
            pt(2.0, 1.0, -1.0),
            pt(4.0, -1.0, -2.0),
            pt(6.0, 1.0, -1.0),
            pt(7.0, 3.0, -1.5),
            pt(5.0, 4.0, -1.0),
        ]
    }

    #[test]
    fn the_spline_passes_every_point_and_ends_at_rest_continuous_at_every_knot() {
        let pts = zigzag();
        let plan = plan_spline(
            Vector3::zeros(),
            Vector3::zeros(),
            Vector3::zeros(),
            &pts,
            &LIM,
        );
        let segs = plan.segments();
        // Legs of 2.4-2.5 m: two pieces each, the second ending on the point.
        assert_eq!(segs.len(), 2 * pts.len());
        for (k, s) in segs.iter().enumerate() {
            let (p_end, v_end, a_end) = s.quintic.sample(s.quintic.duration_s);
            assert_eq!(s.kind, SegmentKind::Spline { to_point: k / 2 });
            if k % 2 == 1 {
                assert!(
                    (p_end - pts[k / 2].pos_ned_m).norm() < 1e-9,
                    "point {}",
                    k / 2
                );
            }
            if let Some(next) = segs.get(k + 1) {
                let (p0, v0, a0) = next.quintic.sample(0.0);
                assert!((p0 - p_end).norm() < 1e-9);
                assert!((v0 - v_end).norm() < 1e-9);
                assert!((a0 - a_end).norm() < 1e-9);
                // Optimal knots: jerk is continuous too.
                let j0 = next.quintic.jerk(0.0);
                let j1 = s.quintic.jerk(s.quintic.duration_s);
                assert!(
                    (j0 - j1).norm() < 1e-6 * (1.0 + j1.norm()),
                    "jerk at knot {k}"
                );
                // ... and the curve keeps moving through interior points.
                assert!(v_end.norm() > 0.1, "knot {k} is passed at speed");
            } else {
                assert!(v_end.norm() < 1e-9 && a_end.norm() < 1e-9);
            }
        }
        let (p0, v0, _) = plan.sample(0.0);
        assert!(p0.norm() < 1e-12 && v0.norm() < 1e-12);
    }

    #[test]
    fn every_limit_holds_on_dense_samples() {
        for (lim, pts) in [
            (LIM, zigzag()),
            (
                SplineLimits {
                    max_acc_mps2: 8.0,
                    max_jerk_mps3: 40.0,
                    max_climb_mps: 3.0,
                    max_descent_mps: 3.0,
                },
                zigzag(),
            ),
            (LIM, vec![pt(10.0, 0.0, -1.0), pt(10.0, 0.3, -1.0)]),
        ] {
            let plan = plan_spline(
                Vector3::zeros(),
                Vector3::zeros(),
                Vector3::zeros(),
                &pts,
                &lim,
            );
            let d = plan.duration_s();
            for s in 0..=4000 {
                let t = d * s as f64 / 4000.0;
                let (_, v, a) = plan.sample(t);
                let k = plan.segment_index_at(t).unwrap();
                let seg = &plan.segments()[k];
                let j = seg.quintic.jerk(t - seg.start_s);
                assert!(v.x.hypot(v.y) <= 3.0 * 1.01, "speed {v} at {t}");
                assert!(-v.z <= lim.max_climb_mps * 1.01 && v.z <= lim.max_descent_mps * 1.01);
                assert!(a.norm() <= lim.max_acc_mps2 * 1.01, "acc {a} at {t}");
                assert!(j.norm() <= lim.max_jerk_mps3 * 1.01, "jerk {j} at {t}");
            }
        }
    }

    #[test]
    fn a_stop_point_is_passed_at_rest_and_a_moving_start_keeps_its_velocity() {
        let mut pts = zigzag();
        pts[1].stop = true;
        let v0 = Vector3::new(1.0, 0.5, 0.0);
        let plan = plan_spline(Vector3::zeros(), v0, Vector3::zeros(), &pts, &LIM);
        let s = &plan.segments()[3];
        assert_eq!(s.kind, SegmentKind::Spline { to_point: 1 });
        let (_, v, a) = s.quintic.sample(s.quintic.duration_s);
        assert!(v.norm() < 1e-9 && a.norm() < 1e-9);
        let (_, v_start, _) = plan.sample(0.0);
        assert!((v_start - v0).norm() < 1e-9);
    }

    #[test]
    fn the_spline_is_faster_than_stopping_at_every_corner() {
        let pts = zigzag();
        let mut stops = pts.clone();
        for p in &mut stops {
            p.stop = true;
        }
        let smooth = plan_spline(
            Vector3::zeros(),
            Vector3::zeros(),
            Vector3::zeros(),
            &pts,
            &LIM,
        )
        .duration_s();
        let stopping = plan_spline(
            Vector3::zeros(),
            Vector3::zeros(),
            Vector3::zeros(),
            &stops,
            &LIM,
        )
        .duration_s();
        assert!(smooth < 0.8 * stopping, "{smooth} vs {stopping}");
    }
}
