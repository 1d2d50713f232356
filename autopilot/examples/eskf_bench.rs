//! Times the ES-EKF's predict and GPS fusion (BENCHMARKS.md): ns per call, median of 5 runs of
//! 200 000 calls, on a filter in steady hover so that every fusion is accepted. Each fusion
//! starts from the same filter state (restored by a copy whose cost, timed alone, is
//! subtracted), so that repeated fusions do not shrink the covariance to its bounds. The
//! criterion benchmark `cargo bench -p autopilot --bench eskf` times every fusion.
//!
//! `cargo run --release -p autopilot --example eskf_bench`

use std::hint::black_box;
use std::time::Instant;

use autopilot::estimation::eskf::gps::GpsObservation;
use autopilot::estimation::eskf::{Eskf, EskfParams, InitialSigmas, NominalState};
use nalgebra::{UnitQuaternion, Vector3};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let params = EskfParams::default();
    let sigmas = InitialSigmas {
        pos_ned_m: Vector3::new(0.5, 0.5, 0.8),
        vel_ned_mps: Vector3::repeat(0.1),
        attitude_rad: Vector3::repeat(0.02),
        accel_bias_mps2: 0.05,
        gyro_bias_radps: 0.01,
    };
    let accel = Vector3::new(0.0, 0.0, -link::GRAVITY_MPS2);
    let gyro = Vector3::zeros();
    let n = 200_000;
    let (mut predict_ns, mut gps_ns) = (vec![], vec![]);
    for _ in 0..5 {
        let mut f = Eskf::new(
            params.clone(),
            NominalState::at_rest(Vector3::zeros(), UnitQuaternion::identity()),
            &sigmas,
        );
        let t = Instant::now();
        for _ in 0..n {
            f.predict(black_box(&accel), black_box(&gyro), black_box(0.004))
                .unwrap();
        }
        predict_ns.push(t.elapsed().as_nanos() as f64 / n as f64);
        let obs = GpsObservation {
            pos_ned_m: Vector3::zeros(),
            vel_ned_mps: Vector3::zeros(),
            pos_sigma_ned_m: Vector3::new(0.5, 0.5, 0.8),
            vel_sigma_mps: 0.1,
            age_s: 0.0,
        };
        let base = f.clone();
        let t = Instant::now();
        for _ in 0..n {
            f.clone_from(black_box(&base));
            black_box(&f);
        }
        let copy = t.elapsed();
        let t = Instant::now();
        for _ in 0..n {
            f.clone_from(black_box(&base));
            black_box(f.fuse_gps_position(black_box(&obs), true).unwrap());
        }
        gps_ns.push(t.elapsed().saturating_sub(copy).as_nanos() as f64 / n as f64);
    }
    println!(
        "ES-EKF predict (17-state, IMU step):   median {:.0} ns per call  {predict_ns:.0?}",
        median(predict_ns.clone())
    );
    println!(
        "ES-EKF GPS position fusion (3 axes):   median {:.0} ns per call  {gps_ns:.0?}",
        median(gps_ns.clone())
    );
}
