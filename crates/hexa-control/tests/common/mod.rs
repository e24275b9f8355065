//! Shared test set-up: the reference figure-8 (3 m × 1.5 m, 12 s laps, 5 m up).

#![allow(dead_code)] // each test binary uses its own part

use hexa_control::{FlatnessReference, Trajectory};
use hexa_model::Model;
use nalgebra::Vector3;

pub fn figure8(yaw: f64) -> Trajectory {
    Trajectory::Figure8 {
        center: Vector3::new(0.0, 0.0, 5.0),
        size: [3.0, 1.5],
        period: 12.0,
        yaw,
    }
}

/// The figure-8 through the flatness map of the Table 1 vehicle with a known mean wind.
pub fn figure8_reference(wind: Vector3<f64>) -> FlatnessReference {
    FlatnessReference::new(figure8(0.0), Model::default(), wind)
}
