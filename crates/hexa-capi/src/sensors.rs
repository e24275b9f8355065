//! `HexaSensors`: the simulated sensors a problem's `[sensors]` describe (noise, biases,
//! rates, latencies, seeded as the file says), sampled from the C plant; and the reading
//! as C holds it.

use hexa_estimation::{Observation, Reading, SensorKind};
use hexa_sim::sensors::{Sensors, SimulatedSensors};

use crate::ffi::{give, guard, object, object_mut, take_back, Failure, HexaStatus};
use crate::plant::HexaPlant;
use crate::problem::HexaProblem;
use crate::HEXA_NX;

/// A sensor (`HEXA_SENSOR_*`; an integer so that a value outside the list is an error).
pub type HexaSensor = u32;
/// Gyroscope and accelerometer: `values` = body rates (3, rad/s), specific force (3, m/s²).
pub const HEXA_SENSOR_IMU: HexaSensor = 0;
/// Position, E, m (3).
pub const HEXA_SENSOR_POSITION: HexaSensor = 1;
/// Velocity, E, m/s (3).
pub const HEXA_SENSOR_VELOCITY: HexaSensor = 2;
/// Euler angles, rad (3).
pub const HEXA_SENSOR_ATTITUDE: HexaSensor = 3;
/// Heading, rad (1).
pub const HEXA_SENSOR_HEADING: HexaSensor = 4;
/// Barometric altitude, m (1).
pub const HEXA_SENSOR_BARO: HexaSensor = 5;
/// The full state, exactly (12).
pub const HEXA_SENSOR_STATE: HexaSensor = 6;
/// The most readings one sample gives: one per sensor.
pub const HEXA_MAX_READINGS: usize = 7;

const KINDS: [SensorKind; 7] = SensorKind::ALL;

/// One reading: which sensor, when it was taken and when it reaches an estimator (s), and
/// its `count` values.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct HexaReading {
    /// `HEXA_SENSOR_*`.
    pub sensor: HexaSensor,
    /// When the sensor took it, s.
    pub taken: f64,
    /// When it reaches the estimator, s.
    pub arrives: f64,
    /// How many of `values` it has.
    pub count: u32,
    /// Its values, as `HEXA_SENSOR_*` says.
    pub values: [f64; HEXA_NX],
}

fn of(r: &Reading) -> HexaReading {
    let kind = r.what.kind();
    HexaReading {
        sensor: KINDS.iter().position(|k| *k == kind).unwrap_or_default() as u32,
        taken: r.taken,
        arrives: r.arrives,
        count: kind.dim() as u32,
        values: r.what.values(),
    }
}

/// The reading `r` describes, its values checked finite.
pub(crate) fn reading(r: &HexaReading) -> Result<Reading, Failure> {
    let kind = usize::try_from(r.sensor)
        .ok()
        .and_then(|i| KINDS.get(i))
        .ok_or_else(|| {
            Failure::invalid(format!(
                "reading.sensor: {}: not a HEXA_SENSOR_ value (0..6)",
                r.sensor
            ))
        })?;
    let want = kind.dim();
    if r.count as usize != want {
        return Err(Failure::invalid(format!(
            "reading.count: {}: a {} reading has {want} values",
            r.count,
            kind.name()
        )));
    }
    let v = &r.values[..want];
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(Failure::invalid(format!(
            "reading.values[{i}]: {}: must be finite",
            v[i]
        )));
    }
    let what = Observation::from_values(*kind, v)
        .ok_or_else(|| Failure::invalid("reading: its values do not fit its sensor"))?;
    Ok(Reading {
        taken: r.taken,
        arrives: r.arrives,
        what,
    })
}

/// The simulated sensors (opaque). One thread at a time may use them; they may move
/// between threads.
pub struct HexaSensors {
    sensors: SimulatedSensors,
}

/// The simulated sensors of `problem`'s `[sensors]`, into `*out`. A problem without
/// sensors is refused.
#[no_mangle]
pub unsafe extern "C" fn hexa_sensors_from_problem(
    problem: *const HexaProblem,
    out: *mut *mut HexaSensors,
) -> HexaStatus {
    guard(|| {
        let p = object(problem, "problem")?.six("hexa_sensors_from_problem")?;
        let e = p
            .estimation()
            .filter(|e| e.kind != hexa_sim::EstimatorKind::Observer)
            .ok_or_else(|| Failure::invalid("problem: has no [sensors]"))?;
        give(
            out,
            HexaSensors {
                sensors: SimulatedSensors::new(e.spec, e.seed),
            },
        )
    })
}

/// The readings the sensors take of `plant` at `t` (s), into `readings` (room for
/// `capacity`; `HEXA_MAX_READINGS` is always enough), their number into `*count`. A
/// reading reaches an estimator at its `arrives`.
#[no_mangle]
pub unsafe extern "C" fn hexa_sensors_sample(
    sensors: *mut HexaSensors,
    t: f64,
    plant: *const HexaPlant,
    readings: *mut HexaReading,
    capacity: usize,
    count: *mut usize,
) -> HexaStatus {
    guard(|| {
        let s = object_mut(sensors, "sensors")?;
        let plant = object(plant, "plant")?;
        if !t.is_finite() {
            return Err(Failure::invalid(format!("t: {t}: must be finite")));
        }
        if readings.is_null() {
            return Err(crate::ffi::null("readings"));
        }
        if capacity < HEXA_MAX_READINGS {
            return Err(Failure::invalid(format!(
                "capacity: {capacity}: must be at least HEXA_MAX_READINGS ({HEXA_MAX_READINGS})"
            )));
        }
        let n = object_mut(count, "count")?;
        *n = 0;
        s.sensors.sample(t, plant.plant(), &mut |r| {
            if *n < capacity {
                // SAFETY: `*n < capacity`, the caller's room.
                unsafe { readings.add(*n).write(of(&r)) };
                *n += 1;
            }
        });
        Ok(())
    })
}

/// Switches `sensor` (`HEXA_SENSOR_*`) off or on, as an outage event does.
#[no_mangle]
pub unsafe extern "C" fn hexa_sensors_set_available(
    sensors: *mut HexaSensors,
    sensor: HexaSensor,
    available: bool,
) -> HexaStatus {
    guard(|| {
        let kind = usize::try_from(sensor)
            .ok()
            .and_then(|i| KINDS.get(i))
            .ok_or_else(|| {
                Failure::invalid(format!("sensor: {sensor}: not a HEXA_SENSOR_ value (0..6)"))
            })?;
        object_mut(sensors, "sensors")?
            .sensors
            .set_available(*kind, available);
        Ok(())
    })
}

/// Frees the sensors (null is ignored).
#[no_mangle]
pub unsafe extern "C" fn hexa_sensors_free(sensors: *mut HexaSensors) {
    take_back(sensors);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sensor_numbers_are_the_kinds_in_order() {
        for (n, kind) in [
            (HEXA_SENSOR_IMU, SensorKind::Imu),
            (HEXA_SENSOR_POSITION, SensorKind::Position),
            (HEXA_SENSOR_VELOCITY, SensorKind::Velocity),
            (HEXA_SENSOR_ATTITUDE, SensorKind::Attitude),
            (HEXA_SENSOR_HEADING, SensorKind::Heading),
            (HEXA_SENSOR_BARO, SensorKind::Baro),
            (HEXA_SENSOR_STATE, SensorKind::State),
        ] {
            assert_eq!(KINDS[n as usize], kind);
        }
        assert_eq!(KINDS.len(), HEXA_MAX_READINGS);
    }
}
