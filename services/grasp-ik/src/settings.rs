//! `config/grasp.toml`: the heuristic's and the IK's settings, validated.

use std::path::Path;

use serde::Deserialize;

use crate::grasp::GraspOptions;
use crate::ik::IkOptions;
use crate::request::RequestOptions;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct Heuristic {
    step_deg: f64,
    max_deviation_deg: f64,
    wrist_offset_deg: f64,
    standoff_m: f64,
    grasp_height_fraction: f64,
    max_grasp_height_m: f64,
    min_grasp_height_m: f64,
    approach_elevation_deg: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct Ik {
    position_tol_m: f64,
    orientation_tol_rad: f64,
    solutions_per_grasp: usize,
    attempts_per_grasp: usize,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Service {
    #[serde(default)]
    require_approach: bool,
    #[serde(default)]
    tilted_approach_deg: f64,
    #[serde(default = "one")]
    tilted_approach_tries: u32,
}

fn one() -> u32 {
    1
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    heuristic: Heuristic,
    ik: Ik,
    #[serde(default)]
    service: Service,
}

/// Reads the settings; every error names the file and the field and says what is accepted.
pub fn load(path: &Path) -> Result<RequestOptions, homearm_settings::SettingsError> {
    let file = path.display().to_string();
    let text = homearm_settings::read(path)?;
    let f: File = homearm_settings::parse(&text, &file)?;
    let r = homearm_settings::Ranges::new(&file);
    let range = |field: &str, v: f64, lo: f64, hi: f64| r.within(field, v, lo, hi);
    let h = &f.heuristic;
    range("heuristic.step_deg", h.step_deg, 0.5, 90.0)?;
    range("heuristic.max_deviation_deg", h.max_deviation_deg, 0.0, 180.0)?;
    range("heuristic.wrist_offset_deg", h.wrist_offset_deg, -90.0, 90.0)?;
    range("heuristic.standoff_m", h.standoff_m, 0.0, 0.3)?;
    range(
        "heuristic.grasp_height_fraction",
        h.grasp_height_fraction,
        0.0,
        1.0,
    )?;
    range("heuristic.max_grasp_height_m", h.max_grasp_height_m, 0.0, 1.0)?;
    range(
        "heuristic.min_grasp_height_m",
        h.min_grasp_height_m,
        0.0,
        h.max_grasp_height_m,
    )?;
    range(
        "heuristic.approach_elevation_deg",
        h.approach_elevation_deg,
        -60.0,
        60.0,
    )?;
    range(
        "service.tilted_approach_deg",
        f.service.tilted_approach_deg,
        0.0,
        60.0,
    )?;
    range(
        "service.tilted_approach_tries",
        f64::from(f.service.tilted_approach_tries),
        1.0,
        6.0,
    )?;
    let steepest = f.service.tilted_approach_deg * f64::from(f.service.tilted_approach_tries);
    if steepest > 60.0 {
        return Err(r.error(
            "service.tilted_approach_tries",
            format!(
                "{} tries of {} degrees tilt the approach {steepest} degrees: at most 60 are accepted",
                f.service.tilted_approach_tries, f.service.tilted_approach_deg
            ),
        ));
    }
    range("ik.position_tol_m", f.ik.position_tol_m, 1e-6, 0.05)?;
    range("ik.orientation_tol_rad", f.ik.orientation_tol_rad, 1e-5, 0.5)?;
    range(
        "ik.solutions_per_grasp",
        f.ik.solutions_per_grasp as f64,
        1.0,
        16.0,
    )?;
    range(
        "ik.attempts_per_grasp",
        f.ik.attempts_per_grasp as f64,
        1.0,
        1000.0,
    )?;
    let d = RequestOptions::default();
    Ok(RequestOptions {
        grasp: GraspOptions {
            step_deg: h.step_deg,
            max_deviation_deg: h.max_deviation_deg,
            wrist_offset_deg: h.wrist_offset_deg,
            standoff_m: h.standoff_m,
            grasp_height_fraction: h.grasp_height_fraction,
            max_grasp_height_m: h.max_grasp_height_m,
            min_grasp_height_m: h.min_grasp_height_m,
            approach_elevation_deg: h.approach_elevation_deg,
        },
        ik: IkOptions {
            position_tol: f.ik.position_tol_m,
            orientation_tol: f.ik.orientation_tol_rad,
            ..d.ik
        },
        solutions_per_grasp: f.ik.solutions_per_grasp,
        attempts_per_grasp: f.ik.attempts_per_grasp,
        require_approach: f.service.require_approach,
        tilted_approach_deg: f.service.tilted_approach_deg,
        tilted_approach_tries: f.service.tilted_approach_tries,
    })
}
