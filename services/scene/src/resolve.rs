//! A parsed scene file validated and resolved into the robot's base frame: the base pose, each
//! surface's boxes, each object on its supporting surface. Every error names the file and field.

use std::collections::BTreeSet;

use nalgebra::{Isometry3, Point2, Translation3, Vector2, Vector3};

use super::*;

/// The checks of one file's fields.
struct Checks<'a> {
    file: &'a str,
}

impl Checks<'_> {
    fn err(&self, field: String, message: String) -> SceneError {
        SceneError {
            file: self.file.to_string(),
            field,
            message,
        }
    }

    fn finite(&self, field: String, v: &[f64]) -> Result<(), SceneError> {
        if v.iter().all(|x| x.is_finite()) {
            Ok(())
        } else {
            Err(self.err(field, format!("{v:?} must be finite numbers")))
        }
    }

    /// A length in `lo..=hi` metres (the range check every settings file uses).
    fn range(&self, field: String, v: f64, (lo, hi): (f64, f64)) -> Result<(), SceneError> {
        homearm_settings::Ranges::new(self.file)
            .within(&field, v, lo, hi)
            .map_err(|e| self.err(field, format!("{} (metres)", e.message)))
    }
}

/// An object already placed, for overlap checks: its id, surface, support height and footprint.
struct Taken {
    id: u32,
    surface: String,
    top: f64,
    footprint: Footprint,
}

pub(super) fn resolve(f: SceneFile, file: &str) -> Result<Scene, SceneError> {
    let ck = Checks { file };
    let world_from_base = base_pose(&f, &ck)?;
    let base_from_world = world_from_base.inverse();
    let mut names = BTreeSet::new();
    let mut boxes = Vec::new();
    // Each surface's footprint in the scene frame, in file order.
    let mut surfaces: Vec<Footprint> = Vec::new();
    for (i, s) in f.surfaces.iter().enumerate() {
        let field = |x: &str| format!("surface[{i}] ('{}').{x}", s.name);
        if s.name.is_empty() || !names.insert(s.name.clone()) {
            return Err(ck.err(field("name"), "must be non-empty and unique".into()));
        }
        let footprint = check_surface(s, &f.base_pose, &field, &ck)?;
        check_bin_support(s, &f, &field, &ck)?;
        surface_boxes(s, standing_height(s, &f), &base_from_world, &mut boxes);
        surfaces.push(footprint);
    }
    let mut ids = BTreeSet::new();
    let mut objects: Vec<PlacedObject> = Vec::new();
    let mut taken: Vec<Taken> = Vec::new();
    for (i, o) in f.objects.iter().enumerate() {
        let field = |x: &str| format!("object[{i}] (id {}).{x}", o.id);
        if !ids.insert(o.id) {
            return Err(ck.err(field("id"), "is used by another object".into()));
        }
        let placed = place_object(o, &f, &surfaces, &taken, &field, &ck)?;
        let world_from_object = Isometry3::from_parts(
            Translation3::new(o.position[0], o.position[1], placed.top + placed.height / 2.0),
            yaw(o.yaw_deg),
        );
        let surface = f.surfaces[placed.support].name.clone();
        objects.push(PlacedObject {
            id: o.id,
            label: o.label.clone(),
            kind: o.kind,
            base_from_object: base_from_world * world_from_object,
            dimensions: placed.dims,
            surface: surface.clone(),
            support_z: (base_from_world * nalgebra::Point3::new(0.0, 0.0, placed.top)).z,
        });
        taken.push(Taken {
            id: o.id,
            surface,
            top: placed.top,
            footprint: placed.footprint,
        });
    }
    Ok(Scene {
        file: f,
        world_from_base,
        boxes,
        objects,
        unseen: Vec::new(),
    })
}

/// The robot's base in the scene frame (on the floor).
fn base_pose(f: &SceneFile, ck: &Checks) -> Result<Isometry3<f64>, SceneError> {
    ck.finite("base_pose.position".into(), &f.base_pose.position)?;
    ck.finite("base_pose.yaw_deg".into(), &[f.base_pose.yaw_deg])?;
    if f.base_pose.position[2].abs() > SUPPORT_TOL_M {
        return Err(ck.err(
            "base_pose.position[2]".into(),
            "the base stands on the floor: z must be 0".into(),
        ));
    }
    Ok(Isometry3::from_parts(
        Translation3::from(Vector3::from(f.base_pose.position)),
        yaw(f.base_pose.yaw_deg),
    ))
}

/// A surface's sizes, levels and place (nothing but a table may reach over the robot's base);
/// its footprint.
fn check_surface(
    s: &Surface,
    base: &BasePose,
    field: &dyn Fn(&str) -> String,
    ck: &Checks,
) -> Result<Footprint, SceneError> {
    ck.finite(field("center"), &s.center)?;
    ck.finite(field("yaw_deg"), &[s.yaw_deg])?;
    for (k, v) in s.size.iter().enumerate() {
        ck.range(field(&format!("size[{k}]")), *v, SURFACE_SIZE_M)?;
    }
    ck.range(field("height"), s.height, SURFACE_HEIGHT_M)?;
    ck.range(field("thickness"), s.thickness, (0.005, 0.2))?;
    if s.thickness >= s.height {
        return Err(ck.err(
            field("thickness"),
            format!("{} must be below the height {}", s.thickness, s.height),
        ));
    }
    for (k, l) in s.levels.iter().enumerate() {
        if s.kind != SurfaceKind::Shelf {
            return Err(ck.err(field("levels"), "only a shelf has levels".into()));
        }
        ck.range(
            field(&format!("levels[{k}]")),
            *l,
            (s.thickness, s.height - s.thickness),
        )?;
    }
    let fp = Footprint::Rect {
        c: Point2::new(s.center[0], s.center[1]),
        half: Vector2::new(s.size[0] / 2.0, s.size[1] / 2.0),
        yaw: s.yaw_deg.to_radians(),
    };
    let base_fp = Footprint::Circle {
        c: Point2::new(base.position[0], base.position[1]),
        r: ROBOT_BASE_RADIUS_M,
    };
    if fp.overlaps(&base_fp, 0.0) && s.kind != SurfaceKind::Table {
        return Err(ck.err(field("center"), "overlaps the robot's base footprint".into()));
    }
    Ok(fp)
}

/// The height a surface stands at, scene frame: a bin's on the top of the surface it is `on`,
/// everything else on the floor (checked by [`check_bin_support`]).
pub(super) fn standing_height(s: &Surface, f: &SceneFile) -> f64 {
    s.on.as_ref()
        .and_then(|n| f.surfaces.iter().find(|o| &o.name == n))
        .map_or(0.0, |o| o.height)
}

/// A surface's rim or top height over the floor, scene frame.
fn top_height(s: &Surface, f: &SceneFile) -> f64 {
    standing_height(s, f) + s.height
}

/// A bin has room inside its walls; only a bin stands `on` something, and that is a table or
/// counter of the scene whose top holds the bin's footprint.
fn check_bin_support(
    s: &Surface,
    f: &SceneFile,
    field: &dyn Fn(&str) -> String,
    ck: &Checks,
) -> Result<(), SceneError> {
    if s.kind == SurfaceKind::Bin && s.size.iter().any(|l| *l < 2.0 * s.thickness + 0.02) {
        return Err(ck.err(
            field("size"),
            format!(
                "{:?} leaves less than 0.02 m inside walls {} m thick",
                s.size, s.thickness
            ),
        ));
    }
    let Some(name) = &s.on else {
        return Ok(());
    };
    if s.kind != SurfaceKind::Bin {
        return Err(ck.err(field("on"), "only a bin stands on another surface".into()));
    }
    let Some(under) = f.surfaces.iter().find(|o| &o.name == name) else {
        return Err(ck.err(field("on"), format!("'{name}' is not a surface of this scene")));
    };
    if !matches!(under.kind, SurfaceKind::Table | SurfaceKind::Counter) {
        return Err(ck.err(
            field("on"),
            format!(
                "'{name}' is a {:?}: a bin stands on a table, a counter or the floor",
                under.kind
            ),
        ));
    }
    let fp = Footprint::Rect {
        c: Point2::new(s.center[0], s.center[1]),
        half: Vector2::new(s.size[0] / 2.0, s.size[1] / 2.0),
        yaw: s.yaw_deg.to_radians(),
    };
    if !fp.inside_rect(
        Point2::new(under.center[0], under.center[1]),
        Vector2::new(under.size[0] / 2.0, under.size[1] / 2.0),
        under.yaw_deg.to_radians(),
        0.0,
    ) {
        return Err(ck.err(field("center"), format!("the bin overhangs the edge of '{name}'")));
    }
    Ok(())
}

/// The boxes a surface is made of, in the base frame: a table's top and legs, a counter's
/// block, a shelf's side panels and boards, a wall, a bin's bottom and walls (standing at `z0`).
fn surface_boxes(
    s: &Surface,
    z0: f64,
    base_from_world: &Isometry3<f64>,
    boxes: &mut Vec<(String, BoxShape)>,
) {
    let half = Vector2::new(s.size[0] / 2.0, s.size[1] / 2.0);
    let world_from_surface = s.world_from_surface();
    let mut add = |x: f64, y: f64, z: f64, hx: f64, hy: f64, hz: f64| {
        let pose = base_from_world * world_from_surface * Isometry3::translation(x, y, z0 + z);
        boxes.push((
            s.name.clone(),
            BoxShape {
                base_from_box: pose,
                half_extents: Vector3::new(hx, hy, hz),
            },
        ));
    };
    let t = s.thickness;
    match s.kind {
        SurfaceKind::Table => {
            add(0.0, 0.0, s.height - t / 2.0, half.x, half.y, t / 2.0);
            let leg = 0.02_f64.min(half.x / 4.0).min(half.y / 4.0);
            let leg_h = (s.height - t) / 2.0;
            for (sx, sy) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)] {
                add(
                    sx * (half.x - leg * 2.0),
                    sy * (half.y - leg * 2.0),
                    leg_h,
                    leg,
                    leg,
                    leg_h,
                );
            }
        }
        SurfaceKind::Counter => add(0.0, 0.0, s.height / 2.0, half.x, half.y, s.height / 2.0),
        SurfaceKind::Shelf => {
            let side = t / 2.0;
            add(0.0, half.y - side, s.height / 2.0, half.x, side, s.height / 2.0);
            add(0.0, -half.y + side, s.height / 2.0, half.x, side, s.height / 2.0);
            for z in s.levels.iter().chain(std::iter::once(&s.height)) {
                add(0.0, 0.0, z - t / 2.0, half.x, half.y - t, t / 2.0);
            }
        }
        SurfaceKind::Wall => add(0.0, 0.0, s.height / 2.0, half.x, half.y, s.height / 2.0),
        SurfaceKind::Bin => {
            let (w, hz) = (t / 2.0, s.height / 2.0);
            add(0.0, 0.0, w, half.x, half.y, w);
            add(half.x - w, 0.0, hz, w, half.y, hz);
            add(-half.x + w, 0.0, hz, w, half.y, hz);
            add(0.0, half.y - w, hz, half.x - t, w, hz);
            add(0.0, -half.y + w, hz, half.x - t, w, hz);
        }
    }
}

/// An object checked and put on its surface.
struct Placed {
    /// Index of the supporting surface.
    support: usize,
    /// Height of the surface's top (or shelf level) it stands on, scene frame.
    top: f64,
    height: f64,
    dims: [f64; 3],
    footprint: Footprint,
}

fn place_object(
    o: &Object,
    f: &SceneFile,
    surfaces: &[Footprint],
    taken: &[Taken],
    field: &dyn Fn(&str) -> String,
    ck: &Checks,
) -> Result<Placed, SceneError> {
    if o.label.is_empty() || o.label.len() > 31 || !o.label.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(ck.err(field("label"), "must be 1-31 printable ASCII characters".into()));
    }
    if o.position.len() != 2 && o.position.len() != 3 {
        return Err(ck.err(
            field("position"),
            format!("has {} values; accepted [x, y] or [x, y, z]", o.position.len()),
        ));
    }
    ck.finite(field("position"), &o.position)?;
    ck.finite(field("yaw_deg"), &[o.yaw_deg])?;
    let (footprint, dims, height) = object_shape(o, field, ck)?;
    let support = support_of(o, f, surfaces, &footprint, field, ck)?;
    let s = &f.surfaces[support];
    let top = surface_top(o, s, f, field, ck)?;
    if o.position.len() == 3 {
        let dz = o.position[2] - top;
        if dz.abs() > SUPPORT_TOL_M {
            let (how, mm) = if dz > 0.0 { ("floats", dz) } else { ("is", -dz) };
            let place = if dz > 0.0 { "above" } else { "inside" };
            return Err(ck.err(
                field("position[2]"),
                format!(
                    "the object {how} {:.1} mm {place} '{}' (top at {top} m)",
                    mm * 1000.0,
                    s.name
                ),
            ));
        }
    }
    if s.kind == SurfaceKind::Shelf {
        let above = s
            .levels
            .iter()
            .chain(std::iter::once(&s.height))
            .filter(|z| **z > top + 1e-9)
            .fold(f64::INFINITY, |a, b| a.min(*b));
        if top + height > above - s.thickness {
            return Err(ck.err(
                field("height"),
                format!("the object does not fit under the next board of '{}'", s.name),
            ));
        }
    }
    check_clear(&footprint, s, top, f, surfaces, taken, field, ck)?;
    Ok(Placed {
        support,
        top,
        height,
        dims,
        footprint,
    })
}

/// A cylinder's or box's footprint, dimensions (`[radius, height, 0]` or `[x, y, height]`) and
/// height.
fn object_shape(
    o: &Object,
    field: &dyn Fn(&str) -> String,
    ck: &Checks,
) -> Result<(Footprint, [f64; 3], f64), SceneError> {
    let c = Point2::new(o.position[0], o.position[1]);
    let height = |kind: &str| {
        o.height
            .ok_or_else(|| ck.err(field("height"), format!("a {kind} needs a height")))
    };
    match o.kind {
        ObjectKind::Cylinder => {
            let r = o
                .radius
                .ok_or_else(|| ck.err(field("radius"), "a cylinder needs a radius".into()))?;
            let h = height("cylinder")?;
            if o.size.is_some() {
                return Err(ck.err(
                    field("size"),
                    "a cylinder takes radius and height, not size".into(),
                ));
            }
            ck.range(field("radius"), r, OBJECT_RADIUS_M)?;
            ck.range(field("height"), h, OBJECT_SIZE_M)?;
            Ok((Footprint::Circle { c, r }, [r, h, 0.0], h))
        }
        ObjectKind::Box => {
            let s = o
                .size
                .ok_or_else(|| ck.err(field("size"), "a box needs a size [x, y]".into()))?;
            let h = height("box")?;
            if o.radius.is_some() {
                return Err(ck.err(field("radius"), "a box takes size and height, not radius".into()));
            }
            ck.range(field("size[0]"), s[0], OBJECT_SIZE_M)?;
            ck.range(field("size[1]"), s[1], OBJECT_SIZE_M)?;
            ck.range(field("height"), h, OBJECT_SIZE_M)?;
            let fp = Footprint::Rect {
                c,
                half: Vector2::new(s[0] / 2.0, s[1] / 2.0),
                yaw: o.yaw_deg.to_radians(),
            };
            Ok((fp, [s[0], s[1], h], h))
        }
    }
}

/// The supporting surface: named, or the one whose footprint holds the object; never a wall,
/// and the object within its edges (a shelf's boards end at its side panels).
fn support_of(
    o: &Object,
    f: &SceneFile,
    surfaces: &[Footprint],
    fp: &Footprint,
    field: &dyn Fn(&str) -> String,
    ck: &Checks,
) -> Result<usize, SceneError> {
    let support = match &o.surface {
        Some(n) => f
            .surfaces
            .iter()
            .position(|s| &s.name == n)
            .ok_or_else(|| ck.err(field("surface"), format!("'{n}' is not a surface of this scene")))?,
        None => surfaces
            .iter()
            .position(|sfp| match *sfp {
                Footprint::Rect { c, half, yaw } => fp.inside_rect(c, half, yaw, 0.0),
                Footprint::Circle { .. } => false,
            })
            .ok_or_else(|| {
                ck.err(
                    field("position"),
                    "is not over any surface: the object would float".into(),
                )
            })?,
    };
    let s = &f.surfaces[support];
    if s.kind == SurfaceKind::Wall {
        return Err(ck.err(
            field("surface"),
            format!("'{}' is a wall: nothing stands on it", s.name),
        ));
    }
    let Footprint::Rect { c, half, yaw: syaw } = surfaces[support] else {
        unreachable!("surface footprints are rectangles")
    };
    let inset = match s.kind {
        SurfaceKind::Shelf => Vector2::new(half.x, half.y - s.thickness),
        SurfaceKind::Bin => half.add_scalar(-s.thickness),
        _ => half,
    };
    if !fp.inside_rect(c, inset, syaw, 0.0) {
        return Err(ck.err(
            field("position"),
            format!("the object overhangs the edge of '{}'", s.name),
        ));
    }
    Ok(support)
}

/// The height the object stands at: the surface's top, a shelf's level, a bin's bottom.
fn surface_top(
    o: &Object,
    s: &Surface,
    f: &SceneFile,
    field: &dyn Fn(&str) -> String,
    ck: &Checks,
) -> Result<f64, SceneError> {
    match (s.kind, o.level) {
        (SurfaceKind::Shelf, Some(l)) => {
            if l > s.levels.len() {
                return Err(ck.err(
                    field("level"),
                    format!("{l} is not a level of shelf '{}': 0..={}", s.name, s.levels.len()),
                ));
            }
            Ok(s.levels.get(l).copied().unwrap_or(s.height))
        }
        (_, Some(_)) => Err(ck.err(field("level"), "only objects on a shelf have a level".into())),
        (SurfaceKind::Bin, None) => Ok(standing_height(s, f) + s.thickness),
        (_, None) => Ok(s.height),
    }
}

/// The object overlaps no object already on the same support, and stands inside no wall, counter,
/// shelf or bin taller than its support.
#[allow(clippy::too_many_arguments)]
fn check_clear(
    fp: &Footprint,
    s: &Surface,
    top: f64,
    f: &SceneFile,
    surfaces: &[Footprint],
    taken: &[Taken],
    field: &dyn Fn(&str) -> String,
    ck: &Checks,
) -> Result<(), SceneError> {
    for t in taken {
        if t.surface == s.name && (t.top - top).abs() < 1e-9 && fp.overlaps(&t.footprint, 0.0) {
            return Err(ck.err(field("position"), format!("overlaps object {}", t.id)));
        }
    }
    for (other, ps) in f.surfaces.iter().zip(surfaces) {
        let solid = matches!(
            other.kind,
            SurfaceKind::Wall | SurfaceKind::Counter | SurfaceKind::Shelf | SurfaceKind::Bin
        );
        if other.name != s.name && solid && fp.overlaps(ps, 0.0) && top_height(other, f) > top {
            return Err(ck.err(
                field("position"),
                format!("the object is inside '{}'", other.name),
            ));
        }
    }
    Ok(())
}
