//! `homearm seeds learn` and `homearm bench seeds`: a small learning run is reproducible and
//! writes seeds the planner settings accept; the bench races the pools it documents; bad input
//! exits 2 with one line naming the file or flag. Times are never asserted.

use std::path::Path;

use homearm_e2e::{Scratch, homearm};
use serde_json::Value;

fn config() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config")
        .display()
        .to_string()
}

fn learn(out: &Path) -> Value {
    let o = homearm(&[
        "seeds",
        "learn",
        "--scenes",
        "2",
        "--seed",
        "3",
        "--targets",
        "2",
        "--candidates",
        "6",
        "--shortlist",
        "2",
        "--keep",
        "2",
        "--json",
        "--config",
        &config(),
        "--out",
        &out.to_string_lossy(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("JSON on stdout")
}

#[test]
fn learning_is_reproducible_and_its_seeds_race() {
    let dir = Scratch::new("seeds-learn");
    let (a, b) = (dir.0.join("a.toml"), dir.0.join("b.toml"));
    let v = learn(&a);
    learn(&b);
    let text = std::fs::read_to_string(&a).unwrap();
    // Chosen by QP counts, not times: the same file every run.
    assert_eq!(text, std::fs::read_to_string(&b).unwrap());
    assert!(v["problems"].as_u64().unwrap() >= 2, "{v}");
    // Two racing seeds of the settings, then the two shortlisted candidates.
    let reported = v["seeds"].as_array().unwrap();
    assert_eq!(reported.len(), 4, "{v}");
    assert!(reported[2]["clear"].is_u64() && reported[0]["clear"].is_null());
    for key in ["existing_pool", "chosen_pool"] {
        assert_eq!(v[key]["seeds"].as_array().unwrap().len(), 2, "{v}");
    }
    assert_eq!(v["learned"].as_array().unwrap().len(), 2);
    assert_eq!(text.matches("[[seed]]").count(), 2);
    assert!(text.contains("name = \"learned1\"") && text.contains("via_q = ["));

    let o = homearm(&[
        "bench",
        "seeds",
        "--seeds",
        &a.to_string_lossy(),
        "--scenes",
        "1",
        "--seed",
        "1001",
        "--targets",
        "1",
        "--json",
        "--config",
        &config(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let pools = v["pools"].as_array().unwrap();
    let names: Vec<&str> = pools.iter().map(|p| p["pool"].as_str().unwrap()).collect();
    assert_eq!(names[0], "straight+wing");
    assert!(names.contains(&"straight+wing+learned1") && names.contains(&"learned1+wing"));
    assert_eq!(*names.last().unwrap(), "learned1+learned2");
    for p in pools {
        assert_eq!(p["n"], v["problems"], "{p}");
        let won: u64 = p["winners"]
            .as_object()
            .unwrap()
            .values()
            .map(|w| w.as_u64().unwrap())
            .sum();
        assert_eq!(won, p["success"].as_u64().unwrap(), "{p}");
    }
}

fn fails_with(args: &[&str], needle: &str) {
    let mut all = args.to_vec();
    let cfg = config();
    all.extend(["--config", &cfg]);
    let o = homearm(&all);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains(needle), "{args:?}: {err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(o.stdout.is_empty());
}

#[test]
fn bad_seed_files_and_arguments_exit_2() {
    let dir = Scratch::new("seeds-bad");
    let out = dir.0.join("seeds.txt");
    fails_with(&["seeds", "learn", "--out", &out.to_string_lossy()], "--out");
    fails_with(
        &["seeds", "learn", "--keep", "0", "--out", "x.toml"],
        "at least 1",
    );
    let write = |name: &str, text: &str| {
        let p = dir.0.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_string_lossy().to_string()
    };
    let bad = [
        (
            "short.toml",
            "[[seed]]\nname = \"a\"\nvia_q = [0.1, 0.2]\n",
            "via_q has 2 values",
        ),
        (
            "limits.toml",
            "[[seed]]\nname = \"a\"\nvia_q = [9, 0, 0, 0, 0, 0, 0]\n",
            "outside joint 0",
        ),
        (
            "taken.toml",
            "[[seed]]\nname = \"wing\"\nvia = \"hang\"\n",
            "already a seed",
        ),
        (
            "both.toml",
            "[[seed]]\nname = \"a\"\n",
            "exactly one of via and via_q",
        ),
        (
            "unknown.toml",
            "[[seed]]\nname = \"a\"\nvia = \"hang\"\ncolour = 1\n",
            "unknown field",
        ),
        ("named.toml", "[[seed]]\nname = \"a\"\nvia = \"nowhere\"\n", "via"),
        ("empty.toml", "seed = []\n", "no [[seed]] entries"),
    ];
    for (name, text, needle) in bad {
        let f = write(name, text);
        fails_with(&["bench", "seeds", "--seeds", &f, "--scenes", "1"], needle);
        fails_with(&["bench", "seeds", "--seeds", &f, "--scenes", "1"], name);
    }
    fails_with(
        &[
            "bench",
            "seeds",
            "--seeds",
            &dir.0.join("missing.toml").to_string_lossy(),
        ],
        "missing.toml",
    );
}
