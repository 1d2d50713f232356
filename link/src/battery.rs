//! A battery's reading, as the simulator measures it and the autopilot reads it: on the wire a
//! MAVLink BATTERY_STATUS (147), sent by the simulator in its frame datagram (HIL_* carries no
//! battery; PX4's SITL simulates its battery inside the autopilot instead, which would leave
//! the simulator's rotor load out of it).

use mavlink::dialects::common::{
    MavBatteryChargeState, MavBatteryFunction, MavBatteryType, MavMessage, BATTERY_STATUS_DATA,
};

/// Most cells BATTERY_STATUS carries one by one (`voltages`; 4 more in `voltages_ext`).
pub const MAX_CELLS: u8 = 14;

/// One reading of the pack, SI units.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BatteryReading {
    /// Terminal voltage of the pack under the present load, V.
    pub voltage_v: f64,
    /// Series cells (each reported at `voltage_v / cells`).
    pub cells: u8,
    /// Current drawn, A.
    pub current_a: f64,
    /// Charge drawn since the start, mAh.
    pub consumed_mah: f64,
    /// Energy drawn since the start, J.
    pub consumed_j: f64,
    /// Charge left, 0..=1.
    pub remaining: f64,
    pub temperature_c: f64,
}

impl BatteryReading {
    /// What the pack itself can say: charged, or empty (cut off). The warning levels are the
    /// reader's (the autopilot's BAT_LOW_THR and friends).
    pub fn pack_state(&self) -> MavBatteryChargeState {
        if self.remaining <= 0.0 {
            MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_UNHEALTHY
        } else {
            MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK
        }
    }

    /// BATTERY_STATUS: cell voltages (mV, the pack split evenly), current (cA), consumed (mAh,
    /// hJ), remaining (%), temperature (cdegC); `time_remaining_s` 0 when not estimated.
    pub fn to_mavlink(
        &self,
        time_remaining_s: i32,
        charge_state: MavBatteryChargeState,
    ) -> MavMessage {
        let cells = self.cells.clamp(1, MAX_CELLS);
        let cell_mv = (self.voltage_v / f64::from(cells) * 1000.0)
            .round()
            .clamp(0.0, 65_534.0) as u16;
        let mut voltages = [u16::MAX; 10];
        let mut voltages_ext = [0u16; 4];
        for i in 0..usize::from(cells) {
            if i < 10 {
                voltages[i] = cell_mv;
            } else {
                voltages_ext[i - 10] = cell_mv;
            }
        }
        MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
            current_consumed: self.consumed_mah.round() as i32,
            energy_consumed: (self.consumed_j / 100.0).round() as i32,
            temperature: (self.temperature_c * 100.0)
                .round()
                .clamp(-32_767.0, 32_766.0) as i16,
            voltages,
            current_battery: (self.current_a * 100.0).round().clamp(0.0, 32_767.0) as i16,
            id: 0,
            battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
            mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
            battery_remaining: (self.remaining * 100.0).round().clamp(0.0, 100.0) as i8,
            time_remaining: time_remaining_s,
            charge_state,
            voltages_ext,
            ..Default::default()
        })
    }

    /// Reads a BATTERY_STATUS (ours or another simulator's): `None` when it says nothing
    /// usable (no voltage, or a remaining charge outside 0..=100 %).
    pub fn from_mavlink(m: &BATTERY_STATUS_DATA) -> Option<Self> {
        let mut cells: Vec<u16> = m
            .voltages
            .iter()
            .copied()
            .take_while(|v| *v != u16::MAX)
            .collect();
        if cells.len() == 10 {
            cells.extend(m.voltages_ext.iter().copied().take_while(|v| *v != 0));
        }
        if cells.is_empty() || !(0..=100).contains(&m.battery_remaining) {
            return None;
        }
        let voltage_v = cells.iter().map(|v| f64::from(*v)).sum::<f64>() * 1e-3;
        Some(Self {
            voltage_v,
            cells: cells.len() as u8,
            current_a: if m.current_battery < 0 {
                0.0
            } else {
                f64::from(m.current_battery) * 0.01
            },
            consumed_mah: f64::from(m.current_consumed.max(0)),
            consumed_j: f64::from(m.energy_consumed.max(0)) * 100.0,
            remaining: f64::from(m.battery_remaining) * 0.01,
            temperature_c: if m.temperature == i16::MAX {
                f64::NAN
            } else {
                f64::from(m.temperature) * 0.01
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reading_survives_the_wire_in_wire_units() {
        let r = BatteryReading {
            voltage_v: 15.2,
            cells: 4,
            current_a: 18.37,
            consumed_mah: 1234.4,
            consumed_j: 67_890.0,
            remaining: 0.753,
            temperature_c: 25.0,
        };
        let MavMessage::BATTERY_STATUS(m) = r.to_mavlink(600, r.pack_state()) else {
            unreachable!()
        };
        assert_eq!(&m.voltages[..5], &[3800, 3800, 3800, 3800, u16::MAX]);
        assert_eq!((m.current_battery, m.current_consumed), (1837, 1234));
        assert_eq!((m.battery_remaining, m.time_remaining), (75, 600));
        let back = BatteryReading::from_mavlink(&m).unwrap();
        assert!((back.voltage_v - 15.2).abs() < 1e-9);
        assert_eq!(back.cells, 4);
        assert!((back.current_a - 18.37).abs() < 1e-9);
        assert!((back.remaining - 0.75).abs() < 1e-9);
        // A 14-cell pack uses the extension.
        let big = BatteryReading { cells: 14, ..r };
        let MavMessage::BATTERY_STATUS(m) = big.to_mavlink(0, big.pack_state()) else {
            unreachable!()
        };
        assert_eq!(BatteryReading::from_mavlink(&m).unwrap().cells, 14);
        // Nothing usable: no voltage, or an unknown remaining charge.
        let none = BATTERY_STATUS_DATA {
            voltages: [u16::MAX; 10],
            ..m
        };
        assert!(BatteryReading::from_mavlink(&none).is_none());
        let unknown = BATTERY_STATUS_DATA {
            battery_remaining: -1,
            ..m
        };
        assert!(BatteryReading::from_mavlink(&unknown).is_none());
    }
}
