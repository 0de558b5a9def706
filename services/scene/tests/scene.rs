//! Scene files: the shipped ones validate, geometry lands in the base frame, generation is
//! reproducible, and each kind of bad input names the file and field.

use std::path::{Path, PathBuf};

use homearm_scene::{ObjectKind, Scene, generate};

fn scenes_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenes")
}

#[test]
fn shipped_scenes_validate() {
    let mut n = 0;
    for e in std::fs::read_dir(scenes_dir()).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            Scene::load(&p).unwrap_or_else(|e| panic!("{e}"));
            n += 1;
        }
    }
    assert!(n >= 4, "kitchen_table, table2 and cluttered scenes");
}

#[test]
fn kitchen_table_geometry_in_the_base_frame() {
    let s = Scene::load(&scenes_dir().join("kitchen_table.toml")).unwrap();
    let bottle = s.objects.iter().find(|o| o.label == "bottle").unwrap();
    assert_eq!(bottle.kind, ObjectKind::Cylinder);
    let c = bottle.base_from_object.translation.vector;
    // Centre = bottom (on the 0.74 m table) + half the height.
    assert!((c.z - (0.74 + 0.125)).abs() < 1e-12);
    assert!((c.x - 0.58).abs() < 1e-12 && (c.y + 0.20).abs() < 1e-12);
    assert_eq!(bottle.dimensions, [0.035, 0.25, 0.0]);
    // The table top slab is a box whose top face is at 0.74 m.
    let (_, top) = s
        .boxes
        .iter()
        .find(|(n, b)| n == "table" && b.half_extents.x > 0.3)
        .unwrap();
    assert!((top.base_from_box.translation.z + top.half_extents.z - 0.74).abs() < 1e-12);
    let json = serde_json::to_value(homearm_scene::show::SceneShow::of(&s)).unwrap();
    assert_eq!(json["objects"].as_array().unwrap().len(), 4);
    assert!(
        json["surfaces"]
            .as_array()
            .unwrap()
            .iter()
            .any(|x| x["name"] == "table")
    );
}

#[test]
fn base_pose_moves_everything_into_the_robot_frame() {
    let text = r#"
name = "moved"
[base_pose]
position = [1.0, 2.0, 0.0]
yaw_deg = 90.0
[[surface]]
name = "t"
kind = "table"
center = [1.0, 2.8]
size = [0.8, 1.2]
height = 0.75
[[object]]
id = 7
label = "can"
kind = "cylinder"
position = [1.1, 2.6]
radius = 0.03
height = 0.1
"#;
    let s = Scene::parse(text, "moved.toml").unwrap();
    let c = s.object(7).unwrap().base_from_object.translation.vector;
    // The robot faces +y of the scene: (1.1, 2.6) is 0.6 ahead and 0.1 to the right.
    assert!((c.x - 0.6).abs() < 1e-9 && (c.y + 0.1).abs() < 1e-9, "{c}");
}

#[test]
fn generation_is_reproducible_and_valid() {
    let a = generate(42, 10).unwrap();
    let b = generate(42, 10).unwrap();
    assert_eq!(a.to_toml(), b.to_toml());
    assert_eq!(a.objects.len(), 10);
    assert_ne!(generate(43, 10).unwrap().to_toml(), a.to_toml());
    // The TOML round-trips through the validator.
    let again = Scene::parse(&a.to_toml(), "regen.toml").unwrap();
    assert_eq!(again.objects, a.objects);
}

fn bad(extra_object: &str) -> String {
    let text = format!(
        r#"
name = "bad"
[[surface]]
name = "table"
kind = "table"
center = [0.8, 0.0]
size = [0.8, 1.2]
height = 0.74
[[object]]
id = 1
label = "bottle"
kind = "cylinder"
position = [0.6, 0.0]
radius = 0.035
height = 0.25
{extra_object}
"#
    );
    Scene::parse(&text, "bad.toml").unwrap_err().to_string()
}

#[test]
fn bad_scenes_name_the_file_and_field() {
    let cases: [(&str, &[&str]); 9] = [
        ("colour = 1", &["bad.toml", "colour"]),
        (
            "[[object]]\nid = 2\nlabel = \"can\"\nkind = \"cylinder\"\nposition = [0.62, 0.0]\nradius = 0.03\nheight = 0.1",
            &["object[1]", "overlaps object 1"],
        ),
        (
            "[[object]]\nid = 2\nlabel = \"can\"\nkind = \"cylinder\"\nposition = [0.6, 0.3, 0.80]\nradius = 0.03\nheight = 0.1",
            &["position[2]", "floats 60.0 mm"],
        ),
        (
            "[[object]]\nid = 2\nlabel = \"can\"\nkind = \"cylinder\"\nposition = [0.6, 0.3, 0.70]\nradius = 0.03\nheight = 0.1",
            &["position[2]", "inside 'table'"],
        ),
        (
            "[[object]]\nid = 2\nlabel = \"can\"\nkind = \"cylinder\"\nposition = [0.6, 0.3]\nradius = 35\nheight = 0.1",
            &["radius", "metres"],
        ),
        (
            "[[object]]\nid = 2\nlabel = \"can\"\nkind = \"cylinder\"\nposition = [2.6, 0.3]\nradius = 0.03\nheight = 0.1",
            &["position", "float"],
        ),
        (
            "[[object]]\nid = 1\nlabel = \"can\"\nkind = \"cylinder\"\nposition = [0.6, 0.3]\nradius = 0.03\nheight = 0.1",
            &["id", "another object"],
        ),
        (
            "[[object]]\nid = 2\nlabel = \"can\"\nkind = \"sphere\"\nposition = [0.6, 0.3]\nradius = 0.03\nheight = 0.1",
            &["sphere"],
        ),
        (
            "[[object]]\nid = 2\nlabel = \"box\"\nkind = \"box\"\nposition = [0.6, 0.3]\nheight = 0.1",
            &["size", "needs a size"],
        ),
    ];
    for (extra, needles) in cases {
        let e = bad(extra);
        for n in needles {
            assert!(e.contains(n), "'{n}' not in: {e}");
        }
    }
    let e = Scene::load(Path::new("/no/such/scene.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/no/such/scene.toml"));
}

/// The kitchen table's bin: a bottom and four walls on the floor, its inner bottom and rim in
/// the base frame; objects stand inside it, on its bottom.
#[test]
fn a_bin_is_a_bottom_and_four_walls_that_objects_stand_in() {
    let s = Scene::load(&scenes_dir().join("kitchen_table.toml")).unwrap();
    let bins = s.bins();
    assert_eq!(bins.len(), 1);
    let b = &bins[0];
    assert_eq!(b.floor.name, "bin");
    assert!((b.rim_z - 0.60).abs() < 1e-12);
    assert!(
        (b.floor.position[2] - 0.01).abs() < 1e-12,
        "on the bottom, 1 cm thick"
    );
    assert!((b.floor.size[0] - 0.24).abs() < 1e-12 && (b.floor.size[1] - 0.28).abs() < 1e-12);
    let parts: Vec<_> = s.boxes.iter().filter(|(n, _)| n == "bin").collect();
    assert_eq!(parts.len(), 5, "a bottom and four walls");
    for (_, p) in &parts {
        let top = p.base_from_box.translation.z + p.half_extents.z;
        assert!(top <= 0.60 + 1e-12, "nothing above the rim");
        assert!(
            p.base_from_box.translation.z - p.half_extents.z >= -1e-12,
            "on the floor"
        );
    }
    assert!(s.tops().iter().all(|t| t.name != "bin"), "a bin is no top");
    // A bin on the table, a can inside it; generated scenes get the standard one.
    let text = r#"
name = "bin_on_table"
[[surface]]
name = "table"
kind = "table"
center = [0.8, 0.0]
size = [0.8, 1.2]
height = 0.74
[[surface]]
name = "tray"
kind = "bin"
on = "table"
center = [0.6, 0.3]
size = [0.3, 0.2]
height = 0.08
[[object]]
id = 1
label = "can"
kind = "cylinder"
surface = "tray"
position = [0.6, 0.3]
radius = 0.03
height = 0.1
"#;
    let s = Scene::parse(text, "tray.toml").unwrap();
    let b = &s.bins()[0];
    assert!((b.rim_z - 0.82).abs() < 1e-12 && (b.floor.position[2] - 0.78).abs() < 1e-12);
    assert!(
        (s.objects[0].support_z - 0.78).abs() < 1e-12,
        "on the bin's bottom"
    );
    let again = Scene::parse(&s.to_toml(), "again.toml").unwrap();
    assert_eq!(again.bins(), s.bins(), "written and read back");
    let g = homearm_scene::with_bin(homearm_scene::generate(3, 10).unwrap()).unwrap();
    assert_eq!(g.bins().len(), 1);
    assert_eq!(g.objects, homearm_scene::generate(3, 10).unwrap().objects);
}

#[test]
fn bad_bins_name_the_field() {
    let table = "name = \"b\"\n[[surface]]\nname = \"table\"\nkind = \"table\"\ncenter = [0.8, 0.0]\nsize = [0.8, 1.2]\nheight = 0.74\n";
    let bin = |extra: &str| {
        let text = format!(
            "{table}[[surface]]\nname = \"bin\"\nkind = \"bin\"\nsize = [0.3, 0.2]\nheight = 0.1\n{extra}\n"
        );
        Scene::parse(&text, "bins.toml").unwrap_err().to_string()
    };
    let cases: [(&str, &[&str]); 6] = [
        (
            "center = [0.6, 0.3]\non = \"sofa\"",
            &["surface[1] ('bin').on", "'sofa' is not a surface"],
        ),
        (
            "center = [0.6, 0.3]\non = \"bin\"",
            &["('bin').on", "a bin stands on a table, a counter or the floor"],
        ),
        (
            "center = [1.15, 0.3]\non = \"table\"",
            &["('bin').center", "overhangs the edge of 'table'"],
        ),
        (
            "center = [0.6, 0.3]\nthickness = 0.095",
            &["('bin').size", "inside walls 0.095 m thick"],
        ),
        ("center = [0.0, 0.0]", &["('bin').center", "robot's base"]),
        (
            "center = [0.6, 0.3]\non = \"table\"\n[[object]]\nid = 1\nlabel = \"can\"\nkind = \"cylinder\"\nsurface = \"table\"\nposition = [0.6, 0.3]\nradius = 0.03\nheight = 0.1",
            &["object[0]", "inside 'bin'"],
        ),
    ];
    for (extra, needles) in cases {
        let e = bin(extra);
        for n in needles {
            assert!(e.contains(n), "'{n}' not in: {e}");
        }
    }
    let e = Scene::parse(
        &format!("{table}[[surface]]\nname = \"w\"\nkind = \"wall\"\ncenter = [1.4, 0.0]\nsize = [0.1, 2.0]\nheight = 2.0\non = \"table\"\n"),
        "bins.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("('w').on") && e.contains("only a bin"), "{e}");
}
