//! `homearm scene check / show / generate` through the binary.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn homearm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_homearm"))
        .args(args)
        .output()
        .expect("homearm runs")
}

fn scene(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/scenes")
        .join(name)
}

#[test]
fn show_json_interface() {
    let out = homearm(&[
        "scene",
        "show",
        scene("kitchen_table.toml").to_str().unwrap(),
        "--json",
    ]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for o in v["objects"].as_array().unwrap() {
        for k in ["id", "label", "kind", "position", "dimensions"] {
            assert!(o.get(k).is_some(), "object lacks {k}");
        }
    }
    assert!(v["surfaces"].is_array() && v["base_pose"].is_object());
}

#[test]
fn check_and_generate() {
    assert!(
        homearm(&["scene", "check", scene("table2.toml").to_str().unwrap()])
            .status
            .success()
    );
    let a = homearm(&["scene", "generate", "--seed", "5", "--objects", "6"]);
    let b = homearm(&["scene", "generate", "--seed", "5", "--objects", "6"]);
    assert!(a.status.success());
    assert_eq!(a.stdout, b.stdout, "reproducible from the seed");
    let dir = std::env::temp_dir().join(format!("homearm-scene-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("g.toml");
    assert!(
        homearm(&[
            "scene",
            "generate",
            "--seed",
            "5",
            "--objects",
            "6",
            "--out",
            f.to_str().unwrap()
        ])
        .status
        .success()
    );
    assert!(homearm(&["scene", "check", f.to_str().unwrap()]).status.success());
    // A bin beside the table by default; `--bin false` leaves it out.
    let text = std::fs::read_to_string(&f).unwrap();
    assert!(text.contains("kind = \"bin\""), "{text}");
    let no_bin = String::from_utf8(
        homearm(&[
            "scene",
            "generate",
            "--seed",
            "5",
            "--objects",
            "6",
            "--bin",
            "false",
        ])
        .stdout,
    )
    .unwrap();
    assert!(
        no_bin.contains("kind = \"table\"") && !no_bin.contains("kind = \"bin\""),
        "{no_bin}"
    );
    assert_eq!(
        homearm(&["scene", "generate", "--seed", "5", "--bin", "maybe"])
            .status
            .code(),
        Some(2)
    );
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\n[[object]]\nid = 1\nlabel = \"a\"\nkind = \"cylinder\"\nposition = [0.5, 0]\nradius = 0.03\nheight = 0.1\n").unwrap();
    let out = homearm(&["scene", "check", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml") && err.contains("object[0]"), "{err}");
    assert_eq!(
        homearm(&["scene", "generate", "--seed", "1", "--objects", "0"])
            .status
            .code(),
        Some(2)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn grasp_json_interface_and_bad_input() {
    let out = homearm(&["grasp", "--object", "1", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["theta_best_deg"].is_f64());
    let grasps = v["grasps"].as_array().unwrap();
    // The heuristic's 19 angles, then angles whose open hand would touch the target at the
    // standoff tried again backed off.
    assert!(grasps.len() >= 19, "{}", grasps.len());
    for g in grasps {
        assert!(
            g["theta_deg"].is_f64()
                && g["pose"]["position"].is_array()
                && g["pose"]["quaternion_xyzw"].is_array()
        );
        let ik = g["ik"].as_array().unwrap();
        for w in ik.windows(2) {
            assert!(w[0]["weighted_distance"].as_f64() <= w[1]["weighted_distance"].as_f64());
        }
        for s in ik {
            assert_eq!(s["q"].as_array().unwrap().len(), 7);
        }
    }
    let out = homearm(&["grasp", "--object", "77"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("object 77"));
    assert_eq!(
        homearm(&["grasp", "--object", "1", "--arm", "middle"])
            .status
            .code(),
        Some(2)
    );
}

/// Inputs that are not regular files, or larger than their kind's limit, are refused before
/// they are read: exit 2, one line naming the file and the limit (a FIFO would block a reader,
/// `/dev/urandom` would be read until the kernel kills it).
#[test]
fn devices_fifos_and_oversized_files_are_refused_by_kind() {
    let dir = std::env::temp_dir().join(format!("homearm-limits-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fifo = dir.join("fifo.mcap");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let big = dir.join("big.toml");
    std::fs::File::create(&big).unwrap().set_len(5 << 20).unwrap();
    let (fifo, big) = (fifo.to_str().unwrap(), big.to_str().unwrap());
    let cases: [(&[&str], String); 6] = [
        (
            &["scene", "check", "/dev/urandom"],
            "/dev/urandom: file: not a regular file (a character device); a scene file must be a regular file".into(),
        ),
        (
            &["scene", "check", big],
            format!("{big}: file: 5242880 bytes is larger than the 4 MiB accepted for a scene file"),
        ),
        (
            &["status", "--system", big],
            format!("{big}: file: 5242880 bytes is larger than the 4 MiB accepted for a settings file"),
        ),
        (
            &["robot", "fk", "--urdf", "/dev/zero", "--q", "0"],
            "/dev/zero: not a regular file (a character device); a URDF file must be a regular file".into(),
        ),
        (
            &["latency", fifo],
            format!("{fifo}: not a regular file (a FIFO); a recording file must be a regular file"),
        ),
        (
            &["replay", "--service", "sim", "/dev/urandom"],
            "/dev/urandom: not a regular file (a character device); a recording file must be a regular file".into(),
        ),
    ];
    for (args, expected) in cases {
        let out = homearm(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end(), format!("homearm: error: {expected}"), "{args:?}");
        assert!(out.stdout.is_empty(), "{args:?}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
