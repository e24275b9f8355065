//! `HexaPlant`: the simulated vehicle a problem describes (the nonlinear model with its
//! wind, turbulence, loads, rotor limits and lag), stepped from C: what a C program flies
//! its controller against.

use hexa_model::Thrusts;
use hexa_sim::plant::Plant;
use nalgebra::Vector3;

use crate::ffi::{
    finite_array, give, guard, object, object_mut, rotor_index, take_back, write, Failure,
    HexaStatus,
};
use crate::model::HexaDisturbance;
use crate::problem::HexaProblem;

/// A plant (opaque). One thread at a time may use it; it may move between threads.
pub struct HexaPlant {
    plant: Plant,
    /// Plant steps per control period, and their length.
    steps: usize,
    dt: f64,
}

/// The plant `problem` starts from (its vehicle, integrator, initial state and thrusts,
/// wind, turbulence and its seed, body force and moment; its events are the caller's to
/// apply), into `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_plant_from_problem(
    problem: *const HexaProblem,
    out: *mut *mut HexaPlant,
) -> HexaStatus {
    guard(|| {
        let sc = object(problem, "problem")?
            .six("hexa_plant_from_problem")?
            .scenario();
        give(
            out,
            HexaPlant {
                plant: Plant::for_scenario(sc),
                steps: sc.steps_per_control(),
                dt: sc.dt(),
            },
        )
    })
}

/// The true state (12) into `x`.
#[no_mangle]
pub unsafe extern "C" fn hexa_plant_state(plant: *const HexaPlant, x: *mut f64) -> HexaStatus {
    guard(|| write(x, "x", object(plant, "plant")?.plant.x.as_slice()))
}

/// One control period with `thrusts` (6, N) commanded: the problem's plant steps, the
/// command held (the rotors give what they can of it: within their limits, nothing from
/// a failed one, through their lag if the vehicle has one).
#[no_mangle]
pub unsafe extern "C" fn hexa_plant_advance(
    plant: *mut HexaPlant,
    thrusts: *const f64,
) -> HexaStatus {
    guard(|| {
        let p = object_mut(plant, "plant")?;
        let cmd = Thrusts::from(finite_array::<6>(thrusts, "thrusts")?);
        (0..p.steps).try_for_each(|_| p.step(&cmd))
    })
}

/// One plant step (the problem's `dt`) with `thrusts` (6, N) commanded: for a caller
/// that samples its sensors between them.
#[no_mangle]
pub unsafe extern "C" fn hexa_plant_step(plant: *mut HexaPlant, thrusts: *const f64) -> HexaStatus {
    guard(|| {
        let p = object_mut(plant, "plant")?;
        p.step(&Thrusts::from(finite_array::<6>(thrusts, "thrusts")?))
    })
}

impl HexaPlant {
    pub(crate) fn plant(&self) -> &Plant {
        &self.plant
    }

    fn step(&mut self, cmd: &Thrusts) -> Result<(), Failure> {
        self.plant
            .step(cmd, self.dt)
            .map_err(|e| Failure::new(HexaStatus::HexaModelError, e))
    }
}

/// Rotor `rotor` (1 to 6) gives no thrust from now on.
#[no_mangle]
pub unsafe extern "C" fn hexa_plant_rotor_failed(plant: *mut HexaPlant, rotor: u32) -> HexaStatus {
    guard(|| {
        let i = rotor_index(rotor, hexa_model::NU)?;
        object_mut(plant, "plant")?.plant.healthy[i] = false;
        Ok(())
    })
}

/// The mean wind (turbulence comes on top), body force and moment from now on.
#[no_mangle]
pub unsafe extern "C" fn hexa_plant_set_disturbance(
    plant: *mut HexaPlant,
    disturbance: *const HexaDisturbance,
) -> HexaStatus {
    guard(|| {
        let d = crate::model::disturbance(disturbance)?;
        let p = &mut object_mut(plant, "plant")?.plant;
        p.mean_wind_e = d.wind_e;
        p.force_b = d.force_b;
        p.moment_b = d.moment_b;
        Ok(())
    })
}

/// What an accelerometer on the plant reads now (specific force, B, m/s²) into `accel`
/// (3), and the wind it last felt (E, m/s) into `wind` (3); either may be null.
#[no_mangle]
pub unsafe extern "C" fn hexa_plant_sense(
    plant: *const HexaPlant,
    accel: *mut f64,
    wind: *mut f64,
) -> HexaStatus {
    guard(|| {
        let p = &object(plant, "plant")?.plant;
        if !accel.is_null() {
            let a: Vector3<f64> = p
                .specific_force()
                .map_err(|e| Failure::new(HexaStatus::HexaModelError, e))?;
            write(accel, "accel", a.as_slice())?;
        }
        if !wind.is_null() {
            write(wind, "wind", p.wind_e.as_slice())?;
        }
        Ok(())
    })
}

/// Frees a plant (null is ignored).
#[no_mangle]
pub unsafe extern "C" fn hexa_plant_free(plant: *mut HexaPlant) {
    take_back(plant);
}
