//! The 20 m square at 5 m/s in a 5 m/s wind, flown in one process by the real controllers on
//! the pure simulator with the `PathFollower` (BENCHMARKS.md target: max cross-track <= 1 m,
//! every waypoint within its acceptance radius). The flight itself is the `nav_bench`
//! example's.

#[path = "../examples/nav_bench/square.rs"]
mod square;

use autopilot::navigation::guidance::TrajectoryKind;
use autopilot::navigation::switching::WaypointSwitch;
use square::{fly_square, SquareOptions};

#[test]
fn the_square_in_wind_stays_within_a_metre_and_reaches_every_waypoint() {
    for switching in WaypointSwitch::ALL {
        for trajectory in TrajectoryKind::ALL {
            let o = SquareOptions {
                switching,
                trajectory,
                ..SquareOptions::default()
            };
            let r = fly_square(&o).unwrap();
            println!("{switching} {trajectory}: {r:?}");
            assert!(!r.crashed, "{switching} {trajectory}");
            assert!(r.time_s.is_some(), "{switching} {trajectory}: unfinished");
            assert_eq!(r.reached, r.total, "{switching} {trajectory}");
            assert_eq!(
                r.within_radius, r.total,
                "{switching} {trajectory}: closest {:?}",
                r.closest_m
            );
            assert!(
                r.max_path_dev_m <= 1.0,
                "{switching} {trajectory}: {:.2} m from the square",
                r.max_path_dev_m
            );
            assert!(
                r.max_dz_mid_m <= 1.0,
                "{switching} {trajectory}: mid-leg dZ {:.2} m",
                r.max_dz_mid_m
            );
        }
    }
}
