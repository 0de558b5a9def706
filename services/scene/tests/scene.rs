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
