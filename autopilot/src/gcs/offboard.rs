//! Offboard setpoints from MAVLink: SET_POSITION_TARGET_LOCAL_NED (84) and
//! SET_POSITION_TARGET_GLOBAL_INT (86) decoded by their `type_mask` and `coordinate_frame` into
//! the vehicle's [`OffboardInput`], as PX4's receiver reads them.
//!
//! * An ignore bit makes that component NaN ("not controlled"); so does a NaN in a component
//!   whose bit is clear (MAVSDK fills unused fields with NaN). An infinity is refused.
//! * The force bit (accelerations as forces) is refused, as PX4 refuses it.
//! * Frames other than the four local ones (84) or the three global ones (86) are refused with
//!   the frame named.

use link::common::*;
use nalgebra::Vector3;

use nalgebra::{Quaternion, UnitQuaternion};

use crate::vehicle::{OffboardAttitude, OffboardFrame, OffboardInput};

type Mask = PositionTargetTypemask;

fn pick(mask: Mask, bit: Mask, v: f32, what: &str) -> Result<f64, String> {
    if mask.contains(bit) || v.is_nan() {
        Ok(f64::NAN)
    } else if v.is_finite() {
        Ok(f64::from(v))
    } else {
        Err(format!("setpoint with {what} = {v} refused"))
    }
}

fn triple(
    mask: Mask,
    bits: [Mask; 3],
    v: [f32; 3],
    names: [&str; 3],
) -> Result<Vector3<f64>, String> {
    Ok(Vector3::new(
        pick(mask, bits[0], v[0], names[0])?,
        pick(mask, bits[1], v[1], names[1])?,
        pick(mask, bits[2], v[2], names[2])?,
    ))
}

/// The parts every setpoint message shares.
#[allow(clippy::too_many_arguments)]
fn common(
    frame: OffboardFrame,
    mask: Mask,
    position: Vector3<f64>,
    vel: [f32; 3],
    acc: [f32; 3],
    yaw: f32,
    yaw_rate: f32,
) -> Result<OffboardInput, String> {
    if mask.contains(Mask::POSITION_TARGET_TYPEMASK_FORCE_SET) {
        return Err("force setpoints (type_mask bit 10) refused: not supported".into());
    }
    use PositionTargetTypemask as M;
    Ok(OffboardInput {
        frame,
        position,
        velocity_mps: triple(
            mask,
            [
                M::POSITION_TARGET_TYPEMASK_VX_IGNORE,
                M::POSITION_TARGET_TYPEMASK_VY_IGNORE,
                M::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
            ],
            vel,
            ["vx", "vy", "vz"],
        )?,
        acceleration_mps2: triple(
            mask,
            [
                M::POSITION_TARGET_TYPEMASK_AX_IGNORE,
                M::POSITION_TARGET_TYPEMASK_AY_IGNORE,
                M::POSITION_TARGET_TYPEMASK_AZ_IGNORE,
            ],
            acc,
            ["afx", "afy", "afz"],
        )?,
        yaw_rad: pick(mask, M::POSITION_TARGET_TYPEMASK_YAW_IGNORE, yaw, "yaw")?,
        yaw_rate_radps: pick(
            mask,
            M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
            yaw_rate,
            "yaw_rate",
        )?,
    })
}

const POSITION_BITS: [Mask; 3] = [
    Mask::POSITION_TARGET_TYPEMASK_X_IGNORE,
    Mask::POSITION_TARGET_TYPEMASK_Y_IGNORE,
    Mask::POSITION_TARGET_TYPEMASK_Z_IGNORE,
];

/// SET_POSITION_TARGET_LOCAL_NED.
pub fn decode_local(m: &SET_POSITION_TARGET_LOCAL_NED_DATA) -> Result<OffboardInput, String> {
    let frame = match m.coordinate_frame {
        MavFrame::MAV_FRAME_LOCAL_NED => OffboardFrame::LocalNed,
        MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => OffboardFrame::LocalOffsetNed,
        MavFrame::MAV_FRAME_BODY_NED => OffboardFrame::BodyNed,
        MavFrame::MAV_FRAME_BODY_OFFSET_NED => OffboardFrame::BodyOffsetNed,
        f => {
            return Err(format!(
                "frame {f:?} refused: SET_POSITION_TARGET_LOCAL_NED takes LOCAL_NED, \
                 LOCAL_OFFSET_NED, BODY_NED or BODY_OFFSET_NED"
            ))
        }
    };
    let position = triple(m.type_mask, POSITION_BITS, [m.x, m.y, m.z], ["x", "y", "z"])?;
    common(
        frame,
        m.type_mask,
        position,
        [m.vx, m.vy, m.vz],
        [m.afx, m.afy, m.afz],
        m.yaw,
        m.yaw_rate,
    )
}

/// SET_POSITION_TARGET_GLOBAL_INT: latitude and longitude in 1e-7 deg (both or neither).
pub fn decode_global(m: &SET_POSITION_TARGET_GLOBAL_INT_DATA) -> Result<OffboardInput, String> {
    let frame = match m.coordinate_frame {
        MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => OffboardFrame::GlobalAmsl,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
        | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT
        | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT => OffboardFrame::GlobalRelativeHome,
        f => {
            return Err(format!(
                "frame {f:?} refused: SET_POSITION_TARGET_GLOBAL_INT takes GLOBAL(_INT), \
                 GLOBAL_RELATIVE_ALT(_INT) or GLOBAL_TERRAIN_ALT(_INT)"
            ))
        }
    };
    let mask = m.type_mask;
    let horizontal = !mask.contains(Mask::POSITION_TARGET_TYPEMASK_X_IGNORE)
        && !mask.contains(Mask::POSITION_TARGET_TYPEMASK_Y_IGNORE);
    let (lat, lon) = if horizontal {
        (f64::from(m.lat_int) * 1e-7, f64::from(m.lon_int) * 1e-7)
    } else {
        (f64::NAN, f64::NAN)
    };
    let alt = pick(mask, Mask::POSITION_TARGET_TYPEMASK_Z_IGNORE, m.alt, "alt")?;
    common(
        frame,
        mask,
        Vector3::new(lat, lon, alt),
        [m.vx, m.vy, m.vz],
        [m.afx, m.afy, m.afz],
        m.yaw,
        m.yaw_rate,
    )
}

/// SET_ATTITUDE_TARGET: the attitude (unless its ignore bit is set), else the body rates, and
/// the thrust, which must be given (0..1). A quaternion off unit length by more than 10 %, an
/// infinity, a thrust outside 0..1 or given as a body vector (`thrust_body`) is refused.
pub fn decode_attitude(m: &SET_ATTITUDE_TARGET_DATA) -> Result<OffboardAttitude, String> {
    use AttitudeTargetTypemask as A;
    let mask = m.type_mask;
    if mask.contains(A::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE) {
        return Err("attitude setpoint without a thrust (type_mask bit 7) refused".into());
    }
    if mask.contains(A::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET) {
        return Err("thrust_body (type_mask bit 6) refused: give the collective thrust".into());
    }
    if !(m.thrust.is_finite() && (0.0..=1.0).contains(&m.thrust)) {
        return Err(format!(
            "attitude setpoint with thrust {} refused: 0..1",
            m.thrust
        ));
    }
    let attitude = if mask.contains(A::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) {
        None
    } else {
        let q = Quaternion::new(
            f64::from(m.q[0]),
            f64::from(m.q[1]),
            f64::from(m.q[2]),
            f64::from(m.q[3]),
        );
        let n = q.norm();
        if !(n.is_finite() && (n - 1.0).abs() <= 0.1) {
            return Err(format!(
                "attitude setpoint with quaternion {:?} (norm {n:.3}) refused",
                m.q
            ));
        }
        Some(UnitQuaternion::from_quaternion(q))
    };
    let rate = |bit: A, v: f32, what: &str| -> Result<f64, String> {
        if attitude.is_some() || mask.contains(bit) || v.is_nan() {
            Ok(f64::NAN)
        } else if v.is_finite() {
            Ok(f64::from(v))
        } else {
            Err(format!("attitude setpoint with {what} = {v} refused"))
        }
    };
    Ok(OffboardAttitude {
        attitude,
        body_rates_radps: Vector3::new(
            rate(
                A::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
                m.body_roll_rate,
                "body_roll_rate",
            )?,
            rate(
                A::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
                m.body_pitch_rate,
                "body_pitch_rate",
            )?,
            rate(
                A::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
                m.body_yaw_rate,
                "body_yaw_rate",
            )?,
        ),
        thrust: f64::from(m.thrust),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What MAVSDK's Offboard::set_position_ned sends: position and yaw.
    fn position_ned() -> SET_POSITION_TARGET_LOCAL_NED_DATA {
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: 1.0,
            y: 2.0,
            z: -5.0,
            vx: f32::NAN,
            yaw: 0.5,
            type_mask: Mask::from_bits_truncate(0b0000_1001_1111_1000),
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        }
    }

    #[test]
    fn ignore_bits_and_nans_leave_a_component_uncontrolled() {
        let i = decode_local(&position_ned()).unwrap();
        assert_eq!(i.frame, OffboardFrame::LocalNed);
        assert_eq!(i.position, Vector3::new(1.0, 2.0, -5.0));
        assert!(i.velocity_mps.iter().all(|v| v.is_nan()));
        assert!(i.acceleration_mps2.iter().all(|v| v.is_nan()));
        assert_eq!(i.yaw_rad, 0.5);
        assert!(i.yaw_rate_radps.is_nan());
        // Bits clear but NaN: not controlled either.
        let mut m = position_ned();
        m.type_mask = Mask::empty();
        m.vy = 0.25;
        let i = decode_local(&m).unwrap();
        assert!(i.velocity_mps.x.is_nan());
        assert_eq!(i.velocity_mps.y, 0.25);
    }

    #[test]
    fn infinities_force_and_other_frames_are_refused_by_name() {
        let mut m = position_ned();
        m.y = f32::INFINITY;
        assert!(decode_local(&m).unwrap_err().contains("y = inf refused"));
        let mut m = position_ned();
        m.type_mask |= Mask::POSITION_TARGET_TYPEMASK_FORCE_SET;
        assert!(decode_local(&m).unwrap_err().contains("force"));
        let mut m = position_ned();
        m.coordinate_frame = MavFrame::MAV_FRAME_GLOBAL_INT;
        assert!(decode_local(&m)
            .unwrap_err()
            .contains("MAV_FRAME_GLOBAL_INT"));
        let g = SET_POSITION_TARGET_GLOBAL_INT_DATA {
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        };
        assert!(decode_global(&g).is_err());
    }

    #[test]
    fn attitude_targets_fly_the_attitude_else_the_rates_and_need_a_thrust() {
        // MAVSDK's set_attitude: rates ignored, a unit quaternion, thrust.
        let m = SET_ATTITUDE_TARGET_DATA {
            q: [1.0, 0.0, 0.0, 0.0],
            thrust: 0.6,
            type_mask: AttitudeTargetTypemask::from_bits_truncate(0b0000_0111),
            ..Default::default()
        };
        let a = decode_attitude(&m).unwrap();
        assert_eq!(a.attitude, Some(UnitQuaternion::identity()));
        assert!(a.body_rates_radps.iter().all(|r| r.is_nan()));
        assert_eq!(a.thrust, 0.6f32 as f64);
        // MAVSDK's set_attitude_rate: attitude ignored.
        let r = SET_ATTITUDE_TARGET_DATA {
            body_yaw_rate: 0.5,
            thrust: 0.5,
            type_mask: AttitudeTargetTypemask::from_bits_truncate(0b1000_0000),
            ..Default::default()
        };
        let a = decode_attitude(&r).unwrap();
        assert_eq!(a.attitude, None);
        assert_eq!(a.body_rates_radps, Vector3::new(0.0, 0.0, 0.5));
        for bad in [
            SET_ATTITUDE_TARGET_DATA { thrust: 1.5, ..m },
            SET_ATTITUDE_TARGET_DATA {
                q: [2.0, 0.0, 0.0, 0.0],
                ..m
            },
            SET_ATTITUDE_TARGET_DATA {
                type_mask: AttitudeTargetTypemask::from_bits_truncate(0b0100_0111),
                ..m
            },
            SET_ATTITUDE_TARGET_DATA {
                body_yaw_rate: f32::INFINITY,
                ..r
            },
        ] {
            assert!(decode_attitude(&bad).unwrap_err().contains("refused"));
        }
    }

    #[test]
    fn global_setpoints_carry_degrees_and_their_altitude_reference() {
        let g = SET_POSITION_TARGET_GLOBAL_INT_DATA {
            lat_int: 473_977_420,
            lon_int: 85_455_940,
            alt: 10.0,
            type_mask: Mask::from_bits_truncate(0b0000_1001_1111_1000),
            coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ..Default::default()
        };
        let i = decode_global(&g).unwrap();
        assert_eq!(i.frame, OffboardFrame::GlobalRelativeHome);
        assert!((i.position.x - 47.397742).abs() < 1e-9);
        assert!((i.position.y - 8.545594).abs() < 1e-9);
        assert_eq!(i.position.z, 10.0);
    }
}
