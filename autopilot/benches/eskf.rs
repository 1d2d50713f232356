//! Criterion benchmarks of the ES-EKF's per-call cost (BENCHMARKS.md: predict and GPS fusion
//! <= 1 us each): predict, GPS position (3 axes, and 2 with the barometer as height reference,
//! as in flight), GPS velocity, barometer, magnetometer (3-axis field and heading), drag, and a
//! stereo frame of 1, 50 and 150 features (seed 2's camera looking at a wall of landmarks 3 m
//! ahead; the frame 0.03 s old, against the delayed state).
//!
//! `cargo bench -p autopilot --bench eskf`
//!
//! Every fusion starts from a copy of one filter that has flown 4 s of steady hover with every
//! sensor (a full, correlated covariance), so each call does the work of an accepted fusion;
//! the copy is made outside the timed region (the time includes one `Instant::now` pair, which
//! `timer_overhead` measures alone).

use std::hint::black_box;
use std::time::{Duration, Instant};

use autopilot::estimation::eskf::gps::GpsObservation;
use autopilot::estimation::eskf::vision::StereoFeature;
use autopilot::estimation::eskf::{Eskf, EskfParams, InitialSigmas, NominalState};
use criterion::{criterion_group, criterion_main, Criterion};
use link::geo::{dipole_field_ned_gauss, Geodetic};
use link::vision::StereoCamera;
use nalgebra::{UnitQuaternion, Vector2, Vector3};

const DT_S: f64 = 0.004;

fn params() -> EskfParams {
    EskfParams {
        // The x500's drag model (its vehicle file).
        drag_linear_per_s: [0.04845, 0.04845],
        drag_quadratic_per_m: [0.01938, 0.01938],
        ..EskfParams::default()
    }
}

fn field() -> Vector3<f64> {
    dipole_field_ned_gauss(Geodetic::DEFAULT_HOME.lat_deg)
}

fn gps() -> GpsObservation {
    GpsObservation {
        pos_ned_m: Vector3::new(0.0, 0.0, -5.0),
        vel_ned_mps: Vector3::zeros(),
        pos_sigma_ned_m: Vector3::new(0.5, 0.5, 0.8),
        vel_sigma_mps: 0.1,
        age_s: 0.05,
    }
}

fn accel() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, -link::GRAVITY_MPS2)
}

/// A filter hovering at 5 m after 4 s of IMU at 250 Hz, GPS at 10 Hz, baro and magnetometer at
/// 50 Hz and drag at 20 Hz (noise-free, so every fusion is accepted).
fn hovering_filter() -> Eskf {
    let mut f = Eskf::new(
        params(),
        NominalState::at_rest(Vector3::new(0.0, 0.0, -5.0), UnitQuaternion::identity()),
        &InitialSigmas {
            pos_ned_m: Vector3::new(0.5, 0.5, 0.8),
            vel_ned_mps: Vector3::repeat(0.5),
            attitude_rad: Vector3::new(0.01, 0.01, 0.05),
            accel_bias_mps2: 0.1,
            gyro_bias_radps: 0.01,
        },
    );
    for k in 0..1000 {
        f.predict(&accel(), &Vector3::zeros(), DT_S).unwrap();
        if k % 25 == 24 {
            f.fuse_gps_position(&gps(), false).unwrap();
            f.fuse_gps_velocity(&gps()).unwrap();
        }
        if k % 5 == 0 {
            f.fuse_baro(493.0, 488.0, 0.1).unwrap();
            f.fuse_mag_field(&field(), &field()).unwrap();
        }
        if k % 12 == 0 {
            f.fuse_drag(&Vector2::zeros()).unwrap();
        }
    }
    f
}

/// Up to `n` landmarks on a wall 3 m north of the hovering filter as its camera sees them from
/// where it is (zero innovations), spread over the image.
fn wall_features(f: &Eskf, cam: &StereoCamera, n: usize) -> Vec<StereoFeature> {
    let x = f.nominal();
    let mut v = Vec::new();
    for i in -7..=7 {
        for k in -5..=5 {
            let l = Vector3::new(3.0, 0.3 * f64::from(i), -5.0 + 0.3 * f64::from(k));
            let pc = cam.body_to_camera(&(x.attitude.inverse() * (l - x.pos_ned_m)));
            if let Some((a, b)) = cam.project(&pc) {
                if cam.in_image(&a) && cam.in_image(&b) {
                    v.push(StereoFeature {
                        landmark_ned_m: l,
                        left_px: a,
                        right_px: b,
                    });
                }
            }
        }
    }
    assert!(v.len() >= n, "{} landmarks in view", v.len());
    v.truncate(n);
    v
}

fn bench(c: &mut Criterion) {
    let base = hovering_filter();
    let cam = StereoCamera::default();
    let one = wall_features(&base, &cam, 1);
    let fifty = wall_features(&base, &cam, 50);
    let full = wall_features(&base, &cam, 150);
    let mut g = c.benchmark_group("eskf");

    let mut f = base.clone();
    g.bench_function("predict", |b| {
        b.iter(|| {
            f.predict(
                black_box(&accel()),
                black_box(&Vector3::new(0.01, -0.02, 0.005)),
                black_box(DT_S),
            )
        })
    });

    // Each fusion on a fresh copy of the hovering filter, restored outside the timed region
    // (into the same memory, so that it is as warm in the cache as the filter in flight).
    macro_rules! fusion {
        ($name:expr, |$e:ident| $call:expr) => {
            g.bench_function($name, |b| {
                b.iter_custom(|iters| {
                    let mut $e = base.clone();
                    let mut total = Duration::ZERO;
                    for _ in 0..iters {
                        $e.clone_from(&base);
                        let t = Instant::now();
                        black_box($call).unwrap();
                        total += t.elapsed();
                    }
                    total
                })
            });
        };
    }
    // What the timing itself costs per call (subtract it from the fusions).
    fusion!("timer_overhead", |e| Ok::<_, ()>(e.elapsed_s()));
    fusion!("gps_position_3_axes", |e| e
        .fuse_gps_position(black_box(&gps()), true));
    fusion!("gps_position_horizontal", |e| e
        .fuse_gps_position(black_box(&gps()), false));
    fusion!("gps_velocity", |e| e.fuse_gps_velocity(black_box(&gps())));
    fusion!("baro", |e| e.fuse_baro(black_box(493.0), 488.0, 0.1));
    fusion!("mag_field_3_axes", |e| e
        .fuse_mag_field(black_box(&field()), &field()));
    fusion!("mag_heading", |e| e.fuse_mag_heading(black_box(&field())));
    fusion!("drag", |e| e.fuse_drag(black_box(&Vector2::zeros())));
    fusion!("vision_1_feature", |e| e.fuse_stereo_frame(
        &cam,
        black_box(&one),
        0.03,
        1.0,
        5.0
    ));
    fusion!("vision_frame_50_features", |e| e.fuse_stereo_frame(
        &cam,
        black_box(&fifty),
        0.03,
        1.0,
        5.0
    ));
    fusion!("vision_frame_150_features", |e| e.fuse_stereo_frame(
        &cam,
        black_box(&full),
        0.03,
        1.0,
        5.0
    ));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
