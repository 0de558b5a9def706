//! `config/perception.toml`: the pipeline's settings, each with its default.

use std::path::Path;

use serde::Deserialize;

pub use homearm_settings::SettingsError;

/// Point cloud and voxel grid.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CloudSettings {
    /// Expected frame size, pixels.
    pub width: usize,
    pub height: usize,
    /// Every this many pixels in u and v enter the cloud.
    pub pixel_stride: usize,
    /// Points farther than this from the camera are ignored, metres.
    pub max_depth_m: f64,
    /// The sensor's minimum range (nearer surfaces read as invalid), metres: an object with
    /// points within 3 cm of it is flagged as possibly cut (the default is the R200's).
    pub sensor_min_depth_m: f64,
    /// Voxel side of the downsampled cloud, metres.
    pub voxel_m: f64,
}

impl Default for CloudSettings {
    fn default() -> Self {
        Self {
            width: 640,
            height: 480,
            pixel_stride: 2,
            max_depth_m: 2.5,
            sensor_min_depth_m: 0.5,
            voxel_m: 0.01,
        }
    }
}

/// RANSAC of the supporting plane.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlaneSettings {
    /// Hypotheses drawn.
    pub iterations: usize,
    /// Inlier distance, metres.
    pub inlier_m: f64,
    /// Largest tilt of the plane's normal from the base z axis, degrees.
    pub max_tilt_deg: f64,
    /// Base-frame heights a table may have, metres.
    pub min_height_m: f64,
    pub max_height_m: f64,
    /// Fewest inlier voxels of a table.
    pub min_inliers: usize,
    /// Voxels scored per hypothesis (a random subset; the winner is refit on all).
    pub score_sample: usize,
    /// Seed of the hypotheses (the pipeline is deterministic).
    pub seed: u64,
}

impl Default for PlaneSettings {
    fn default() -> Self {
        Self {
            iterations: 100,
            inlier_m: 0.008,
            max_tilt_deg: 15.0,
            min_height_m: 0.3,
            max_height_m: 1.5,
            min_inliers: 300,
            score_sample: 1500,
            seed: 7,
        }
    }
}

/// Euclidean clustering of what stands on the plane, and the primitive fits.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClusterSettings {
    /// Points at least this far above the plane belong to objects, metres.
    pub min_height_m: f64,
    /// Points higher than this above the plane are ignored, metres.
    pub max_height_m: f64,
    /// Voxels within this many voxel sides (rounded up, at least one) are connected, metres:
    /// with one voxel, points up to two voxels apart join.
    pub tolerance_m: f64,
    /// Fewest points of a cluster.
    pub min_points: usize,
    /// Clusters of more points are not objects (a wall, say).
    pub max_points: usize,
    /// A point within this of a primitive's surface counts for its fit quality, metres.
    pub surface_tol_m: f64,
}

impl Default for ClusterSettings {
    fn default() -> Self {
        Self {
            min_height_m: 0.012,
            max_height_m: 0.5,
            tolerance_m: 0.01,
            min_points: 40,
            max_points: 40_000,
            surface_tol_m: 0.006,
        }
    }
}

/// Association of objects over frames.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackSettings {
    /// An object within this of a track's last position continues it, metres.
    pub gate_m: f64,
    /// A track unseen in this many consecutive frames ends.
    pub max_missed: u32,
    /// A detection box overlapping a cluster's pixel box by at least this IoU labels it.
    pub min_iou: f64,
}

impl Default for TrackSettings {
    fn default() -> Self {
        Self {
            gate_m: 0.05,
            max_missed: 15,
            min_iou: 0.3,
        }
    }
}

/// The obstacle mesh.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeshSettings {
    /// Triangles at most after decimation.
    pub triangle_budget: usize,
    /// Pixel step of the grid the mesh starts from (6: about 1 cm at 1 m).
    pub grid_step_px: usize,
    /// Points within this horizontal distance of the base are in graspable range, metres.
    pub range_m: f64,
    /// Grid edges longer than this (depth discontinuities) are not meshed, metres.
    pub max_edge_m: f64,
    /// The excluded object's box is grown by this before its vertices are removed, metres.
    pub exclude_margin_m: f64,
}

impl Default for MeshSettings {
    fn default() -> Self {
        Self {
            triangle_budget: 8000,
            grid_step_px: 6,
            range_m: 1.3,
            max_edge_m: 0.04,
            exclude_margin_m: 0.015,
        }
    }
}

/// Every setting of the perception pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerceptionSettings {
    pub cloud: CloudSettings,
    pub plane: PlaneSettings,
    pub cluster: ClusterSettings,
    pub track: TrackSettings,
    pub mesh: MeshSettings,
}

impl PerceptionSettings {
    /// Reads and validates a settings file.
    pub fn load(path: &Path) -> Result<Self, SettingsError> {
        Self::parse(&homearm_settings::read(path)?, &path.display().to_string())
    }

    /// Parses and validates settings text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, SettingsError> {
        let s: Self = homearm_settings::parse(text, file)?;
        s.validate(file)?;
        Ok(s)
    }

    /// Checks every value's range.
    pub fn validate(&self, file: &str) -> Result<(), SettingsError> {
        let r = homearm_settings::Ranges::new(file);
        let err = |field: &str, message: String| r.error(field, message);
        let positive = |field: &str, v: f64, max: f64| r.positive(field, v, max);
        let count = |field: &str, v: usize, min: usize, max: usize| r.count(field, v, min, max);
        let c = &self.cloud;
        count("cloud.width", c.width, 1, homearm_ipc_types::sim::DEPTH_WIDTH)?;
        count("cloud.height", c.height, 1, homearm_ipc_types::sim::DEPTH_HEIGHT)?;
        count("cloud.pixel_stride", c.pixel_stride, 1, 16)?;
        positive("cloud.max_depth_m", c.max_depth_m, 20.0)?;
        if !(c.sensor_min_depth_m.is_finite() && (0.0..c.max_depth_m).contains(&c.sensor_min_depth_m)) {
            return Err(err(
                "cloud.sensor_min_depth_m",
                format!("{}: accepted 0 to below cloud.max_depth_m", c.sensor_min_depth_m),
            ));
        }
        positive("cloud.voxel_m", c.voxel_m, 0.1)?;
        let p = &self.plane;
        count("plane.iterations", p.iterations, 1, 100_000)?;
        positive("plane.inlier_m", p.inlier_m, 0.1)?;
        positive("plane.max_tilt_deg", p.max_tilt_deg, 89.0)?;
        positive("plane.max_height_m", p.max_height_m, 5.0)?;
        if !(p.min_height_m.is_finite() && p.min_height_m < p.max_height_m) {
            return Err(err(
                "plane.min_height_m",
                format!("{}: accepted below plane.max_height_m", p.min_height_m),
            ));
        }
        count("plane.min_inliers", p.min_inliers, 3, usize::MAX)?;
        count("plane.score_sample", p.score_sample, 10, usize::MAX)?;
        let k = &self.cluster;
        positive("cluster.min_height_m", k.min_height_m, 0.2)?;
        positive("cluster.max_height_m", k.max_height_m, 3.0)?;
        positive("cluster.tolerance_m", k.tolerance_m, 0.2)?;
        count("cluster.min_points", k.min_points, 5, usize::MAX)?;
        count("cluster.max_points", k.max_points, k.min_points, usize::MAX)?;
        positive("cluster.surface_tol_m", k.surface_tol_m, 0.1)?;
        let t = &self.track;
        positive("track.gate_m", t.gate_m, 1.0)?;
        count("track.max_missed", t.max_missed as usize, 0, 10_000)?;
        positive("track.min_iou", t.min_iou, 1.0)?;
        let m = &self.mesh;
        count(
            "mesh.triangle_budget",
            m.triangle_budget,
            2,
            homearm_ipc_types::perception::MAX_MESH_TRIANGLES,
        )?;
        count("mesh.grid_step_px", m.grid_step_px, 1, 64)?;
        positive("mesh.range_m", m.range_m, 10.0)?;
        positive("mesh.max_edge_m", m.max_edge_m, 1.0)?;
        r.within("mesh.exclude_margin_m", m.exclude_margin_m, 0.0, 0.5)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_file_is_the_defaults() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/perception.toml");
        assert_eq!(
            PerceptionSettings::load(&dir).unwrap(),
            PerceptionSettings::default()
        );
    }

    #[test]
    fn bad_settings_name_the_field() {
        for (text, field) in [
            ("[cloud]\nvoxel_m = 0.0\n", "cloud.voxel_m"),
            ("[cloud]\nvoxels = 1\n", "toml"),
            ("[plane]\nmin_height_m = 2.0\n", "plane.min_height_m"),
            ("[mesh]\ntriangle_budget = 1000000\n", "mesh.triangle_budget"),
            ("[cloud]\nsensor_min_depth_m = 3.0\n", "cloud.sensor_min_depth_m"),
            ("[track]\nmin_iou = 1.5\n", "track.min_iou"),
            ("[cluster]\nmax_points = 3\n", "cluster.max_points"),
        ] {
            let e = PerceptionSettings::parse(text, "p.toml").unwrap_err();
            assert_eq!(
                (e.file.as_str(), e.field.as_str()),
                ("p.toml", field),
                "{text}: {e}"
            );
        }
        let e = PerceptionSettings::load(std::path::Path::new("/nonexistent/perception.toml")).unwrap_err();
        assert_eq!(e.field, "file");
    }
}
