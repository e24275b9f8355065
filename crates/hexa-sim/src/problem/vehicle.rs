//! The `[vehicle]` table (and `[controller.vehicle]` laid over it) read into a checked
//! [`Vehicle`], the model's errors placed at the file's key and line; and vehicle files
//! read alone, for `linearize`, `lqr` and `check`, with any rotor count.

use std::path::Path;

use hexa_model::{AnyVehicle, Vehicle, VehicleParams};

use crate::source::{read_text, ProblemError, Source};

/// The `N`-rotor vehicle `p` describes, its errors at `table`'s keys.
pub(super) fn vehicle<const N: usize>(
    src: &Source,
    table: &str,
    p: VehicleParams,
) -> Result<Vehicle<N>, ProblemError> {
    Vehicle::<N>::new(p).map_err(|e| match e {
        hexa_model::ModelError::BadParameter { key, value, reason } => {
            let path: Vec<&str> = table.split('.').chain([key]).collect();
            src.err(
                &path,
                format!("{}: {reason}", hexa_model::error::short(value)),
            )
        }
        hexa_model::ModelError::BadRotors { rotor, key, reason } => {
            let mut path: Vec<String> = table.split('.').map(String::from).collect();
            match rotor {
                // The row's line, named as a reader counts rotors (from 1).
                Some(i) => {
                    path.extend(["rotors".into(), i.to_string(), key.into()]);
                    let at: Vec<&str> = path.iter().map(String::as_str).collect();
                    ProblemError {
                        key: format!("{table}.rotors[{}].{key}", i + 1),
                        ..src.err(&at, reason)
                    }
                }
                None => {
                    path.push(key.into());
                    let at: Vec<&str> = path.iter().map(String::as_str).collect();
                    src.err(&at, reason)
                }
            }
        }
        other => src.err(&[table], other.to_string()),
    })
}

/// The plant's vehicle with the keys of `[controller.vehicle]` laid over it. (The typed
/// parse has already checked those keys and their types.)
pub(super) fn overlay_vehicle(
    src: &Source,
    plant: &VehicleParams,
) -> Result<VehicleParams, ProblemError> {
    let fail = |m: String| src.err(&["controller", "vehicle"], m);
    let mut base = toml::Table::try_from(plant).map_err(|e| fail(e.to_string()))?;
    let file: toml::Table = toml::from_str(src.text).map_err(|e| fail(e.to_string()))?;
    if let Some(over) = file
        .get("controller")
        .and_then(|c| c.get("vehicle"))
        .and_then(toml::Value::as_table)
    {
        for (k, v) in over {
            base.insert(k.clone(), v.clone());
        }
    }
    toml::Value::Table(base)
        .try_into()
        .map_err(|e: toml::de::Error| fail(e.message().to_string()))
}

/// Reads a vehicle file for `linearize` and `lqr`: a TOML file whose `[vehicle]` table
/// (a problem file works) or, without one, whose top level holds the vehicle keys.
///
/// # Errors
/// [`ProblemError`] naming the file, key and line.
pub fn load_vehicle(path: &Path) -> Result<Vehicle, ProblemError> {
    read_vehicle(path, vehicle)
}

/// As [`load_vehicle`], with as many rotors as the file's table or preset has (4, 6, 8
/// or 12).
///
/// # Errors
/// [`ProblemError`] naming the file, key and line.
pub fn load_any_vehicle(path: &Path) -> Result<AnyVehicle, ProblemError> {
    read_vehicle(path, |src, table, p| {
        Ok(match p.rotor_count() {
            4 => AnyVehicle::Four(vehicle(src, table, p)?),
            8 => AnyVehicle::Eight(vehicle(src, table, p)?),
            12 => AnyVehicle::Twelve(vehicle(src, table, p)?),
            _ => AnyVehicle::Six(vehicle(src, table, p)?),
        })
    })
}

/// The vehicle parameters of a file (its `[vehicle]` table, else its top level), built by
/// `build` with the table's name for the errors.
fn read_vehicle<T>(
    path: &Path,
    build: impl FnOnce(&Source, &str, VehicleParams) -> Result<T, ProblemError>,
) -> Result<T, ProblemError> {
    let (file, text) = read_text(path)?;
    let src = Source::new(&file, &text);
    let table: toml::Table = toml::from_str(&text).map_err(|e| src.toml_error(&e, ""))?;
    let (prefix, value) = match table.get("vehicle") {
        Some(v) => ("vehicle", v.clone()),
        None => ("", toml::Value::Table(table)),
    };
    let params: VehicleParams = serde_path_to_error::deserialize(value).map_err(|e| {
        let key = e.path().to_string();
        let key = if prefix.is_empty() {
            key
        } else {
            format!("{prefix}.{key}")
        };
        let segs: Vec<&str> = key.split('.').collect();
        let mut err = src.err(&segs, e.into_inner().message().to_string());
        err.key = key;
        err
    })?;
    build(
        &src,
        if prefix.is_empty() { "vehicle" } else { prefix },
        params,
    )
}
