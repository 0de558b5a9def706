//! Pictures without a viewer (`homearm plan --plot`, `homearm pick --plot`): a top view and a
//! side view of the scene (static geometry, true and perceived objects), the arm at the start and
//! at the goal, the tool path and the grasp pose, in metres of the robot's base frame; a pick's
//! stage timeline beside them. Drawn with plotters.

use std::path::Path;

use homearm_urdf::RobotModel;
use nalgebra::{Isometry3, Point3, Vector3};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plots::PlotError;

/// A solid to draw, in the base frame.
#[derive(Debug, Clone)]
pub enum Solid {
    Box {
        pose: Isometry3<f64>,
        half_extents: Vector3<f64>,
    },
    /// Axis along the pose's z, centred at its origin.
    Cylinder {
        pose: Isometry3<f64>,
        radius: f64,
        height: f64,
    },
}

impl Solid {
    /// Points whose convex hull, in any projection, is the solid's outline.
    fn hull_points(&self) -> Vec<Point3<f64>> {
        match self {
            Solid::Box {
                pose,
                half_extents: h,
            } => (0..8)
                .map(|i| {
                    let s = |b: usize| if i & b == 0 { -1.0 } else { 1.0 };
                    pose * Point3::new(s(1) * h.x, s(2) * h.y, s(4) * h.z)
                })
                .collect(),
            Solid::Cylinder { pose, radius, height } => (0..48)
                .map(|i| {
                    let a = (i % 24) as f64 / 24.0 * std::f64::consts::TAU;
                    let z = if i < 24 { -height / 2.0 } else { height / 2.0 };
                    pose * Point3::new(radius * a.cos(), radius * a.sin(), z)
                })
                .collect(),
        }
    }
}

/// A labelled solid.
#[derive(Debug, Clone)]
pub struct Item {
    pub label: String,
    pub solid: Solid,
}

/// Everything one picture shows.
#[derive(Debug, Clone, Default)]
pub struct Picture {
    pub title: String,
    /// Tables, shelves, walls.
    pub statics: Vec<Item>,
    /// The objects where they truly are.
    pub objects: Vec<Item>,
    /// The objects as perception estimated them.
    pub perceived: Vec<Item>,
    /// The arm's links (root to tool) at the start and at the goal.
    pub arm_start: Vec<Vector3<f64>>,
    pub arm_goal: Vec<Vector3<f64>>,
    /// The tool at each trajectory sample.
    pub tool_path: Vec<Vector3<f64>>,
    /// The grasp point and the approach direction.
    pub grasp: Option<(Vector3<f64>, Vector3<f64>)>,
    /// A pick's stages in order, ms.
    pub timeline: Vec<(String, f64)>,
}

/// The origins of the links from the root to `tip` at configuration `q` (the arm as a line).
pub fn arm_line(model: &RobotModel, q: &[f64], tip: usize) -> Vec<Vector3<f64>> {
    let poses = model.link_poses(q);
    let mut links = vec![tip];
    while let Some(j) = model.links[*links.last().expect("not empty")].parent_joint {
        links.push(model.joints[j].parent);
    }
    links.iter().rev().map(|&l| poses[l].translation.vector).collect()
}

/// The 2D convex hull (counter-clockwise) of `pts` (Andrew's monotone chain).
fn hull(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.sort_by(|a, b| a.partial_cmp(b).expect("finite coordinates"));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross =
        |o: (f64, f64), a: (f64, f64), b: (f64, f64)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = out.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while out.len() >= start + 2 && cross(out[out.len() - 2], out[out.len() - 1], p) <= 0.0 {
                out.pop();
            }
            out.push(p);
        }
        out.pop();
    }
    out
}

/// A view: which base-frame axes go right and up.
#[derive(Clone, Copy)]
struct View {
    name: &'static str,
    axes: (usize, usize),
    labels: (&'static str, &'static str),
}

const TOP: View = View {
    name: "top view",
    axes: (0, 1),
    labels: ("x forward (m)", "y left (m)"),
};
const SIDE: View = View {
    name: "side view",
    axes: (0, 2),
    labels: ("x forward (m)", "z up (m)"),
};

impl View {
    fn project(&self, p: &Vector3<f64>) -> (f64, f64) {
        (p[self.axes.0], p[self.axes.1])
    }

    fn outline(&self, s: &Solid) -> Vec<(f64, f64)> {
        hull(s.hull_points().iter().map(|p| self.project(&p.coords)).collect())
    }
}

/// Writes `p` as a PNG at `path`: 1500 x 700 pixels, 1900 x 700 with a timeline.
pub fn draw(path: &Path, p: &Picture) -> Result<(), PlotError> {
    crate::plots::register();
    let e = |x: &dyn std::fmt::Display| PlotError {
        path: path.to_path_buf(),
        why: x.to_string(),
    };
    let width = if p.timeline.is_empty() { 1500 } else { 1900 };
    let root = BitMapBackend::new(path, (width, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let root = root.titled(&p.title, ("sans-serif", 24)).map_err(|x| e(&x))?;
    let (views, timeline) = root.split_horizontally(1500);
    let (top, side) = views.split_horizontally(750);
    draw_view(&top, p, TOP).map_err(|x| e(&x))?;
    draw_view(&side, p, SIDE).map_err(|x| e(&x))?;
    if !p.timeline.is_empty() {
        draw_timeline(&timeline, &p.timeline).map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// Axis ranges holding everything drawn, with the same metres per pixel on both axes.
fn ranges(p: &Picture, v: View, pixels: (u32, u32)) -> ((f64, f64), (f64, f64)) {
    let mut pts: Vec<(f64, f64)> = p
        .statics
        .iter()
        .chain(&p.objects)
        .chain(&p.perceived)
        .flat_map(|i| v.outline(&i.solid))
        .collect();
    pts.extend(
        p.arm_start
            .iter()
            .chain(&p.arm_goal)
            .chain(&p.tool_path)
            .map(|q| v.project(q)),
    );
    pts.push((0.0, 0.0));
    let lo = |k: fn(&(f64, f64)) -> f64| pts.iter().map(k).fold(f64::INFINITY, f64::min) - 0.05;
    let hi = |k: fn(&(f64, f64)) -> f64| pts.iter().map(k).fold(f64::NEG_INFINITY, f64::max) + 0.05;
    let (mut x, mut y) = ((lo(|p| p.0), hi(|p| p.0)), (lo(|p| p.1), hi(|p| p.1)));
    let per_px = ((x.1 - x.0) / pixels.0 as f64).max((y.1 - y.0) / pixels.1 as f64);
    let grow = |r: &mut (f64, f64), px: u32| {
        let extra = (per_px * px as f64 - (r.1 - r.0)) / 2.0;
        *r = (r.0 - extra, r.1 + extra);
    };
    grow(&mut x, pixels.0);
    grow(&mut y, pixels.1);
    (x, y)
}

fn draw_view(area: &Area, p: &Picture, v: View) -> DrawResult {
    let (w, h) = area.dim_in_pixel();
    let (x, y) = ranges(p, v, (w.saturating_sub(90), h.saturating_sub(110)));
    let mut chart = ChartBuilder::on(area)
        .caption(v.name, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
    chart
        .configure_mesh()
        .x_desc(v.labels.0)
        .y_desc(v.labels.1)
        .label_style(("sans-serif", 13))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    draw_solids(&mut chart, p, v)?;
    let lines: [(&[Vector3<f64>], RGBColor, &str); 3] = [
        (&p.arm_start, RGBColor(90, 90, 90), "arm at start"),
        (&p.arm_goal, RGBColor(20, 150, 60), "arm at goal"),
        (&p.tool_path, RGBColor(220, 30, 30), "tool path"),
    ];
    for (pts, color, name) in lines {
        if pts.is_empty() {
            continue;
        }
        let xy: Vec<(f64, f64)> = pts.iter().map(|q| v.project(q)).collect();
        chart
            .draw_series(std::iter::once(PathElement::new(
                xy.clone(),
                color.stroke_width(3),
            )))?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], color.stroke_width(3)));
        chart.draw_series(xy.iter().map(|&c| Circle::new(c, 3, color.filled())))?;
    }
    if let Some((at, dir)) = p.grasp {
        let purple = RGBColor(150, 40, 200);
        let from = at - dir * 0.12;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![v.project(&from), v.project(&at)],
                purple.stroke_width(3),
            )))?
            .label("grasp approach")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], purple.stroke_width(3)));
        chart.draw_series(std::iter::once(Circle::new(v.project(&at), 6, purple.filled())))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()?;
    Ok(())
}

type Chart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// The static geometry, true and perceived objects as outlines (filled but the perceived), with
/// a legend entry per kind and, from above, their labels.
fn draw_solids(chart: &mut Chart, p: &Picture, v: View) -> DrawResult {
    let statics = RGBColor(150, 150, 150);
    let truth = RGBColor(40, 100, 220);
    let seen = RGBColor(240, 140, 0);
    let layers: [(&[Item], RGBColor, f64, &str); 3] = [
        (&p.statics, statics, 0.35, "tables, walls"),
        (&p.objects, truth, 0.3, "objects (true)"),
        (&p.perceived, seen, 0.0, "objects (perceived)"),
    ];
    for (items, color, fill, name) in layers {
        if items.is_empty() {
            continue;
        }
        for (k, it) in items.iter().enumerate() {
            let outline = v.outline(&it.solid);
            if fill > 0.0 {
                chart.draw_series(std::iter::once(Polygon::new(
                    outline.clone(),
                    color.mix(fill).filled(),
                )))?;
            }
            let mut closed = outline.clone();
            closed.extend(outline.first().copied());
            let s = chart.draw_series(std::iter::once(PathElement::new(closed, color.stroke_width(2))))?;
            if k == 0 {
                s.label(name)
                    .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
            }
        }
        if v.axes == TOP.axes {
            chart.draw_series(items.iter().filter(|i| !i.label.is_empty()).map(|i| {
                let c = i
                    .solid
                    .hull_points()
                    .iter()
                    .map(|q| q.coords)
                    .sum::<Vector3<f64>>()
                    / i.solid.hull_points().len() as f64;
                Text::new(
                    i.label.clone(),
                    v.project(&c),
                    ("sans-serif", 12).into_font().color(&BLACK),
                )
            }))?;
        }
    }
    Ok(())
}

/// The stages as bars on a time axis, each starting where the one before ended.
fn draw_timeline(area: &Area, stages: &[(String, f64)]) -> DrawResult {
    let total: f64 = stages.iter().map(|s| s.1).sum::<f64>().max(1.0);
    let n = stages.len();
    let mut chart = ChartBuilder::on(area)
        .caption("stages (ms)", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(90)
        .build_cartesian_2d(0.0..total * 1.05, 0.0..n as f64)?;
    let names: Vec<String> = stages.iter().map(|s| s.0.clone()).collect();
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(n * 2 + 1)
        .y_label_formatter(&|y| {
            let i = (*y - 0.5).round();
            if (y - 0.5 - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < n {
                names[n - 1 - i as usize].clone()
            } else {
                String::new()
            }
        })
        .x_desc("ms since the pick began")
        .light_line_style(WHITE.mix(0.0))
        .label_style(("sans-serif", 13))
        .draw()?;
    let mut t = 0.0;
    for (k, (_, ms)) in stages.iter().enumerate() {
        let row = (n - 1 - k) as f64;
        let color = Palette99::pick(k).to_rgba();
        chart.draw_series(std::iter::once(Rectangle::new(
            [(t, row + 0.2), (t + ms.max(total * 0.002), row + 0.8)],
            color.filled(),
        )))?;
        chart.draw_series(std::iter::once(Text::new(
            format!("{ms:.0}"),
            (t + ms + total * 0.01, row + 0.35),
            ("sans-serif", 12),
        )))?;
        t += ms;
    }
    Ok(())
}

/// The scene's static geometry and objects (at their scene poses) as items.
pub fn scene_items(scene: &homearm_scene::Scene) -> (Vec<Item>, Vec<Item>) {
    let statics = scene
        .boxes
        .iter()
        .map(|(_, b)| Item {
            label: String::new(),
            solid: Solid::Box {
                pose: b.base_from_box,
                half_extents: b.half_extents,
            },
        })
        .collect();
    let objects = scene
        .objects
        .iter()
        .map(|o| Item {
            label: format!("{} #{}", o.label, o.id),
            solid: solid_of(
                o.kind == homearm_scene::ObjectKind::Cylinder,
                o.base_from_object,
                &o.dimensions,
            ),
        })
        .collect();
    (statics, objects)
}

/// A cylinder (`[radius, height, _]`) or a box (`[x, y, z]` full sizes) at `pose`.
pub fn solid_of(cylinder: bool, pose: Isometry3<f64>, d: &[f64; 3]) -> Solid {
    if cylinder {
        Solid::Cylinder {
            pose,
            radius: d[0],
            height: d[1],
        }
    } else {
        Solid::Box {
            pose,
            half_extents: Vector3::new(d[0], d[1], d[2]) / 2.0,
        }
    }
}

/// The arm lines, tool path and goal tool pose of a trajectory of `chain` (the other joints at
/// `q_base`), into `p`.
pub fn add_motion(
    p: &mut Picture,
    model: &RobotModel,
    chain: &homearm_urdf::Chain,
    q_base: &[f64],
    start: &[f64],
    points: &[Vec<f64>],
) {
    let at = |q_chain: &[f64]| {
        let mut q = q_base.to_vec();
        chain.scatter(q_chain, &mut q);
        q
    };
    p.arm_start = arm_line(model, &at(start), chain.tip);
    if let Some(last) = points.last() {
        p.arm_goal = arm_line(model, &at(last), chain.tip);
        let goal = model.link_poses(&at(last))[chain.tip];
        p.grasp
            .get_or_insert((goal.translation.vector, goal.rotation * Vector3::z()));
    }
    p.tool_path = points
        .iter()
        .map(|q| model.link_poses(&at(q))[chain.tip].translation.vector)
        .collect();
}

/// Pose from a position and an `[x, y, z, w]` quaternion.
pub fn isometry(p: &[f64; 3], q: &[f64; 4]) -> Isometry3<f64> {
    let r = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
    Isometry3::from_parts(Vector3::new(p[0], p[1], p[2]).into(), r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_of_a_square_and_inner_points_is_the_square() {
        let pts = vec![
            (0.0, 0.0),
            (1.0, 0.0),
            (1.0, 1.0),
            (0.0, 1.0),
            (0.5, 0.5),
            (0.2, 0.7),
            (1.0, 0.5),
        ];
        let h = hull(pts);
        assert_eq!(h, vec![(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]);
    }

    #[test]
    fn an_upright_cylinder_is_a_circle_from_above_and_a_rectangle_from_the_side() {
        let c = Solid::Cylinder {
            pose: Isometry3::translation(1.0, 0.0, 0.5),
            radius: 0.1,
            height: 0.4,
        };
        let top = TOP.outline(&c);
        assert_eq!(top.len(), 24);
        assert!(top.iter().all(|p| ((p.0 - 1.0).hypot(p.1) - 0.1).abs() < 1e-12));
        let side = SIDE.outline(&c);
        assert_eq!(side.len(), 4);
        let (zmin, zmax) = side
            .iter()
            .fold((9.0f64, -9.0f64), |a, p| (a.0.min(p.1), a.1.max(p.1)));
        assert!((zmin - 0.3).abs() < 1e-12 && (zmax - 0.7).abs() < 1e-12);
    }
}
