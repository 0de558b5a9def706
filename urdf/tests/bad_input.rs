//! Each kind of bad input gives one clear error naming the file and the element.

use std::path::{Path, PathBuf};

use homearm_urdf::{LoadOptions, ModelError, Robot, RobotModel};

struct Scratch(PathBuf);

impl Scratch {
    fn new(tag: &str) -> Self {
        let d = std::env::temp_dir().join(format!("homearm-bad-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Self(d)
    }
    fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.0.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn load(p: &Path) -> ModelError {
    RobotModel::from_urdf_file(p, &LoadOptions::default()).expect_err("must be rejected")
}

const HEADER: &str = r#"<?xml version="1.0"?><robot name="bad">"#;

fn joint(name: &str, parent: &str, child: &str) -> String {
    format!(
        r#"<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>
        <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"#
    )
}

#[test]
fn missing_file() {
    let e = load(Path::new("/nonexistent/robot.urdf"));
    assert!(matches!(e, ModelError::Input(_)));
    assert!(e.to_string().contains("/nonexistent/robot.urdf"), "{e}");
}

#[test]
fn malformed_xml() {
    let s = Scratch::new("xml");
    let p = s.write("r.urdf", "<robot name=\"x\"><link name=\"a\"></robot");
    let e = load(&p);
    assert!(matches!(e, ModelError::Parse { .. }), "{e:?}");
    assert!(e.to_string().contains("r.urdf"), "{e}");
}

#[test]
fn joint_naming_an_unknown_link() {
    let s = Scratch::new("unknown");
    let p = s.write(
        "r.urdf",
        &format!(r#"{HEADER}<link name="a"/>{}</robot>"#, joint("j", "a", "ghost")),
    );
    let e = load(&p).to_string();
    assert!(
        e.contains("r.urdf") && e.contains("joint 'j'") && e.contains("'ghost'"),
        "{e}"
    );
}

#[test]
fn kinematic_cycle() {
    let s = Scratch::new("cycle");
    let p = s.write(
        "r.urdf",
        &format!(
            r#"{HEADER}<link name="root"/><link name="a"/><link name="b"/>{}{}{}</robot>"#,
            joint("r_a", "root", "a"),
            joint("a_b", "a", "b"),
            joint("b_a", "b", "a")
        ),
    );
    let e = load(&p).to_string();
    assert!(e.contains("r.urdf") && e.contains("parent"), "{e}");
    // A pure cycle with no root at all.
    let p = s.write(
        "c.urdf",
        &format!(
            r#"{HEADER}<link name="a"/><link name="b"/>{}{}</robot>"#,
            joint("a_b", "a", "b"),
            joint("b_a", "b", "a")
        ),
    );
    let e = load(&p).to_string();
    assert!(e.contains("c.urdf") && e.contains("cycle"), "{e}");
}

fn mesh_robot(mesh: &str) -> String {
    format!(
        r#"{HEADER}<link name="a"><collision><geometry><mesh filename="{mesh}"/></geometry></collision></link></robot>"#
    )
}

#[test]
fn missing_unreadable_and_empty_meshes() {
    let s = Scratch::new("mesh");
    let p = s.write("missing.urdf", &mesh_robot("package://pkg/none.stl"));
    let e = load(&p).to_string();
    assert!(
        e.contains("missing.urdf") && e.contains("link 'a'") && e.contains("not found"),
        "{e}"
    );

    s.write("garbage.stl", "this is not an STL file");
    let p = s.write("garbage.urdf", &mesh_robot("garbage.stl"));
    let e = load(&p).to_string();
    assert!(
        e.contains("garbage.urdf") && e.contains("garbage.stl") && e.contains("STL"),
        "{e}"
    );

    s.write("empty.obj", "# no vertices\n");
    let p = s.write("empty.urdf", &mesh_robot("empty.obj"));
    let e = load(&p).to_string();
    assert!(e.contains("empty.obj") && e.contains("no vertices"), "{e}");

    s.write("flat.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
    let p = s.write("flat.urdf", &mesh_robot("flat.obj"));
    let e = load(&p).to_string();
    assert!(e.contains("degenerate"), "{e}");

    s.write("m.dae", "<COLLADA/>");
    let p = s.write("dae.urdf", &mesh_robot("m.dae"));
    let e = load(&p).to_string();
    assert!(e.contains("accepted: .obj, .stl"), "{e}");
}

#[test]
fn package_paths_resolve_meshes() {
    let s = Scratch::new("pkg");
    std::fs::create_dir_all(s.0.join("share/mypkg/meshes")).unwrap();
    std::fs::write(
        s.0.join("share/mypkg/meshes/box.obj"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n",
    )
    .unwrap();
    let p = s.write("r.urdf", &mesh_robot("package://mypkg/meshes/box.obj"));
    assert!(RobotModel::from_urdf_file(&p, &LoadOptions::default()).is_err());
    let opts = LoadOptions {
        package_paths: vec![s.0.join("share")],
    };
    let m = RobotModel::from_urdf_file(&p, &opts).unwrap();
    assert_eq!(m.links[0].collision.len(), 1);
}

#[test]
fn bad_limits_and_axes() {
    let s = Scratch::new("limits");
    let p = s.write(
        "r.urdf",
        &format!(
            r#"{HEADER}<link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/><child link="b"/>
            <axis xyz="0 0 1"/><limit lower="2" upper="1" effort="1" velocity="1"/></joint></robot>"#
        ),
    );
    let e = load(&p).to_string();
    assert!(e.contains("joint 'j'") && e.contains("lower <= upper"), "{e}");
    let p = s.write(
        "z.urdf",
        &format!(
            r#"{HEADER}<link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/><child link="b"/>
            <axis xyz="0 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#
        ),
    );
    assert!(load(&p).to_string().contains("non-zero"));
}

fn settings_with(s: &Scratch, extra: &str) -> PathBuf {
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/homearm.urdf");
    s.write(
        "robot.toml",
        &format!(
            "urdf = {:?}\n[groups.right_arm]\ntip = \"right_tool_link\"\njoints = [\"right_j1\", \"right_j2\", \"right_j3\", \"right_j4\", \"right_j5\", \"right_j6\", \"right_j7\"]\n{extra}",
            urdf.display().to_string()
        ),
    )
}

#[test]
fn named_config_outside_limits() {
    let s = Scratch::new("cfg");
    let p = settings_with(
        &s,
        "[configs.right_arm]\nwing = [0.0, 0.0, 0.0, 3.5, 0.0, 0.0, 0.0]\n",
    );
    let e = Robot::from_settings(&p).unwrap_err().to_string();
    assert!(
        e.contains("robot.toml") && e.contains("configs.right_arm.wing[3]") && e.contains("right_j4"),
        "{e}"
    );
    let p = settings_with(&s, "[configs.right_arm]\nwing = [0.0, 0.0]\n");
    let e = Robot::from_settings(&p).unwrap_err().to_string();
    assert!(e.contains("has 2 values"), "{e}");
}

#[test]
fn settings_unknown_keys_groups_and_joints() {
    let s = Scratch::new("keys");
    let p = settings_with(&s, "colour = \"red\"\n");
    let e = Robot::from_settings(&p).unwrap_err().to_string();
    assert!(e.contains("robot.toml") && e.contains("colour"), "{e}");
    let p = settings_with(
        &s,
        "[groups.bad]\ntip = \"right_tool_link\"\njoints = [\"left_j1\"]\n",
    );
    let e = Robot::from_settings(&p).unwrap_err().to_string();
    assert!(e.contains("groups.bad") && e.contains("left_j1"), "{e}");
    let p = settings_with(&s, "");
    let r = Robot::from_settings(&p).unwrap();
    let e = r.group("elbow_only").unwrap_err().to_string();
    assert!(
        e.contains("unknown group 'elbow_only'") && e.contains("right_arm"),
        "{e}"
    );
}
