//! `Model` (the vehicle model, its Jacobians, ZOH and wrench map, for 4, 6, 8 or 12
//! rotors), the hover LQR and the DARE.

use hexa_control::Weights;
use hexa_model::{
    with_model, AnyModel, AnyVehicle, Disturbance, Model, State, Thrusts, VehicleParams, NX,
};
use numpy::PyReadonlyArrayDyn;
use pyo3::prelude::*;

use crate::args::{optional3, out1, out2, out_dyn, square, vector, Arg, Arr1, Arr2};
use crate::value_error;

/// The vehicle model: `f`, its analytic Jacobians, the ZOH, hover, the wrench map.
#[pyclass(module = "hexa_mpc._core", name = "Model", frozen)]
pub(crate) struct PyModel {
    model: AnyModel,
}

impl PyModel {
    /// The six-rotor model, for what takes six rotors only (the typed settings: a
    /// `Reference`, `Mpc.from_settings`, `Controller.lqr`).
    pub(crate) fn six(&self, what: &str) -> PyResult<&Model> {
        match &self.model {
            AnyModel::Six(m) => Ok(m),
            other => Err(value_error(format!(
                "{what}: the vehicle has {} rotors: it takes six-rotor models (a problem and Mpc.for_reference fly 4, 8 and 12)",
                other.rotor_count()
            ))),
        }
    }
}

#[pymethods]
impl PyModel {
    /// Parameters as JSON (the keys of a problem file's `[vehicle]`); none: the defaults.
    #[new]
    #[pyo3(signature = (params_json = None))]
    fn new(params_json: Option<&str>) -> PyResult<Self> {
        let params: VehicleParams = match params_json {
            Some(j) => serde_json::from_str(j).map_err(|e| value_error(format!("vehicle: {e}")))?,
            None => VehicleParams::default(),
        };
        let vehicle = AnyVehicle::new(params).map_err(|e| value_error(format!("vehicle: {e}")))?;
        Ok(Self {
            model: AnyModel::new(vehicle),
        })
    }

    /// The parameters, as JSON.
    fn params_json(&self) -> String {
        with_model!(&self.model, m => serde_json::to_string(&m.vehicle.params)).unwrap_or_default()
    }

    /// The number of rotors.
    fn rotor_count(&self) -> usize {
        self.model.rotor_count()
    }

    #[pyo3(signature = (x, thrusts, wind = None, force = None, moment = None))]
    fn f<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArrayDyn<'py, f64>,
        thrusts: PyReadonlyArrayDyn<'py, f64>,
        wind: Option<PyReadonlyArrayDyn<'py, f64>>,
        force: Option<PyReadonlyArrayDyn<'py, f64>>,
        moment: Option<PyReadonlyArrayDyn<'py, f64>>,
    ) -> PyResult<Arr1<'py>> {
        with_model!(&self.model, m => {
            let (x, t, d) = point(&x, &thrusts, wind.as_ref(), force.as_ref(), moment.as_ref())?;
            let f = m.f(&x, &t, &d).map_err(value_error)?;
            Ok(out1(py, &f))
        })
    }

    /// (A, B, Aw, E): ∂f/∂x, ∂f/∂T, ∂f/∂wind (12×3), ∂f/∂(body force, body moment) (12×6).
    #[pyo3(signature = (x, thrusts, wind = None, force = None, moment = None))]
    #[allow(clippy::type_complexity)]
    fn jacobians<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArrayDyn<'py, f64>,
        thrusts: PyReadonlyArrayDyn<'py, f64>,
        wind: Option<PyReadonlyArrayDyn<'py, f64>>,
        force: Option<PyReadonlyArrayDyn<'py, f64>>,
        moment: Option<PyReadonlyArrayDyn<'py, f64>>,
    ) -> PyResult<(Arr2<'py>, Arr2<'py>, Arr2<'py>, Arr2<'py>)> {
        with_model!(&self.model, m => {
            let (x, t, d) = point(&x, &thrusts, wind.as_ref(), force.as_ref(), moment.as_ref())?;
            let j = m.jacobians(&x, &t, &d).map_err(value_error)?;
            let e = m.disturbance_matrix();
            Ok((
                out2(py, &j.A),
                out2(py, &j.B),
                out2(py, &j.Aw),
                out2(py, &e),
            ))
        })
    }

    /// (Ad, Bd, drift): the zero-order hold over `dt` of the Jacobians at (x, thrusts).
    #[pyo3(signature = (x, thrusts, dt, wind = None))]
    fn discretise<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArrayDyn<'py, f64>,
        thrusts: PyReadonlyArrayDyn<'py, f64>,
        dt: f64,
        wind: Option<PyReadonlyArrayDyn<'py, f64>>,
    ) -> PyResult<(Arr2<'py>, Arr2<'py>, Arr1<'py>)> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(value_error(format!(
                "dt: {dt} s: must be a positive finite number"
            )));
        }
        with_model!(&self.model, m => {
            let (x, t, d) = point(&x, &thrusts, wind.as_ref(), None, None)?;
            let j = m.jacobians(&x, &t, &d).map_err(value_error)?;
            let z = hexa_model::Discretiser::default().discretise(&j, dt);
            Ok((out2(py, &z.Ad), out2(py, &z.Bd), out1(py, &z.drift)))
        })
    }

    /// (x, thrusts): hover at `position` with yaw `yaw`.
    #[pyo3(signature = (position = None, yaw = 0.0))]
    fn hover<'py>(
        &self,
        py: Python<'py>,
        position: Option<PyReadonlyArrayDyn<'py, f64>>,
        yaw: f64,
    ) -> PyResult<(Arr1<'py>, Arr1<'py>)> {
        if !yaw.is_finite() {
            return Err(value_error(format!("yaw: {yaw} rad: must be finite")));
        }
        let p = optional3("position", position.as_ref())?;
        with_model!(&self.model, m => {
            let (x, t) = m.hover(p, yaw);
            Ok((out1(py, &x), out1(py, &t)))
        })
    }

    /// The wrench map (4 × n): (thrust along z_B, roll, pitch, yaw moment) = M · thrusts.
    fn wrench_map<'py>(&self, py: Python<'py>) -> Arr2<'py> {
        with_model!(&self.model, m => out2(py, m.vehicle.rotors.allocation()))
    }

    /// The whole wrench map (6 × n): (force x, y, z, moment x, y, z) in B = W · thrusts;
    /// its first two rows are zero unless rotors are tilted (`cant`, a rotor table).
    fn force_moment_map<'py>(&self, py: Python<'py>) -> Arr2<'py> {
        with_model!(&self.model, m => out2(py, m.vehicle.rotors.wrench_map()))
    }

    /// (thrust along z_B, roll, pitch, yaw moment) of the rotor thrusts.
    fn wrench<'py>(
        &self,
        py: Python<'py>,
        thrusts: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Arr1<'py>> {
        with_model!(&self.model, m => {
            let t = vector("thrusts", &thrusts)?;
            Ok(out1(py, &m.vehicle.rotors.wrench(&t)))
        })
    }
}

/// A state, thrusts and disturbance (wind in E, force and moment in B; absent: zero).
pub(crate) fn point<const N: usize>(
    x: Arg<'_, '_>,
    thrusts: Arg<'_, '_>,
    wind: Option<Arg<'_, '_>>,
    force: Option<Arg<'_, '_>>,
    moment: Option<Arg<'_, '_>>,
) -> PyResult<(State, Thrusts<N>, Disturbance)> {
    let d = Disturbance {
        wind_e: optional3("wind", wind)?,
        force_b: optional3("force", force)?,
        moment_b: optional3("moment", moment)?,
    };
    Ok((vector::<NX>("x", x)?, vector::<N>("thrusts", thrusts)?, d))
}

/// (K, P): the LQR about hover with state weights `q` (12) and thrust weights `r` (one per
/// rotor);
/// discrete for the ZOH at `dt` when given, continuous otherwise.
#[pyfunction]
#[pyo3(signature = (model, q, r, dt = None, yaw = 0.0))]
pub(crate) fn lqr<'py>(
    py: Python<'py>,
    model: &PyModel,
    q: PyReadonlyArrayDyn<'py, f64>,
    r: PyReadonlyArrayDyn<'py, f64>,
    dt: Option<f64>,
    yaw: f64,
) -> PyResult<(Arr2<'py>, Arr2<'py>)> {
    with_model!(&model.model, m => {
        let w = Weights::new(vector::<NX>("q", &q)?, vector("r", &r)?).map_err(value_error)?;
        let d = hexa_control::hover_lqr(m, &w, yaw, dt).map_err(value_error)?;
        Ok((out2(py, &d.K), out2(py, &d.P)))
    })
}

/// P: the stabilising solution of the discrete algebraic Riccati equation.
#[pyfunction]
pub(crate) fn dare<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f64>,
    b: PyReadonlyArrayDyn<'py, f64>,
    q: PyReadonlyArrayDyn<'py, f64>,
    r: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Arr2<'py>> {
    let shape = a.as_array().shape().to_vec();
    let n = shape.first().copied().unwrap_or(0);
    let m = b.as_array().shape().get(1).copied().unwrap_or(0);
    if n == 0 || m == 0 {
        return Err(value_error("A and B: need n x n and n x m with n, m >= 1"));
    }
    let a = square("A", &a, n, n)?;
    let b = square("B", &b, n, m)?;
    let q = square("Q", &q, n, n)?;
    let r = square("R", &r, m, m)?;
    let p = hexa_control::riccati::dare(&a, &b, &q, &r).map_err(value_error)?;
    Ok(out_dyn(py, &p))
}
