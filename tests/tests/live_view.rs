//! `homearm view`: a WebSocket client speaking the Foxglove protocol connects to the live view of
//! a running sim and perception, subscribes, and decodes what it is sent.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use foxglove::messages as fm;
use homearm_e2e::{Scratch, bin_dir, homearm, repo, unique_prefix};
use prost::Message as _;
use serde_json::{Value, json};
use tungstenite::client::IntoClientRequest;

const WATCHDOG: Duration = Duration::from_secs(60);

#[test]
fn a_foxglove_client_sees_the_robot_and_the_camera_live() {
    let prefix = unique_prefix("liveview");
    let dir = Scratch::new(&prefix);
    let config = repo().join("config").display().to_string();
    let system = homearm_e2e::sim_and_perception_system(&dir.0, &prefix);
    let system = system.as_str();
    assert!(homearm(&["up", "--detach", "--system", system]).status.success());
    let mut view = Command::new(bin_dir().join("homearm"))
        .args([
            "--config", &config, "view", "--system", system, "--port", "0", "--json",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // "serving the view on ws://127.0.0.1:PORT ..."
    let mut stderr = BufReader::new(view.stderr.take().unwrap());
    let mut line = String::new();
    stderr.read_line(&mut line).unwrap();
    // The rest of stderr is drained, so that nothing the view says later meets a closed pipe.
    let drain = std::thread::spawn(move || std::io::read_to_string(stderr).unwrap());
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("ws://"))
        .expect(&line)
        .to_string();

    let mut request = url.into_client_request().unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::connect(request).unwrap();
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    }
    let wanted = ["/tf", "/robot_description", "/camera/points", "/perception/scene"];
    let mut channels: BTreeMap<u64, String> = BTreeMap::new();
    let mut got: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    let t0 = Instant::now();
    while wanted.iter().any(|t| !got.contains_key(*t)) {
        assert!(
            t0.elapsed() < WATCHDOG,
            "watchdog: got only {:?}",
            got.keys().collect::<Vec<_>>()
        );
        match ws.read().unwrap() {
            tungstenite::Message::Text(t) => {
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["op"] == "advertise" {
                    let mut subs = Vec::new();
                    for c in v["channels"].as_array().unwrap() {
                        let (id, topic) = (c["id"].as_u64().unwrap(), c["topic"].as_str().unwrap());
                        if wanted.contains(&topic) {
                            channels.insert(id, topic.to_string());
                            subs.push(json!({"id": id, "channelId": id}));
                        }
                    }
                    let sub = json!({"op": "subscribe", "subscriptions": subs}).to_string();
                    ws.send(tungstenite::Message::Text(sub.into())).unwrap();
                }
            }
            tungstenite::Message::Binary(b) if b.first() == Some(&1) => {
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap()) as u64;
                got.entry(channels[&sub].clone())
                    .or_default()
                    .push(b[13..].to_vec());
            }
            _ => {}
        }
    }
    drop(ws);
    let robot = homearm_urdf::Robot::from_settings(&repo().join("config/robot.toml")).unwrap();
    let tf = fm::FrameTransforms::decode(&got["/tf"][0][..]).unwrap();
    assert!(tf.transforms.len() >= robot.model.links.len() - 1);
    let pc = fm::PointCloud::decode(&got["/camera/points"][0][..]).unwrap();
    assert!(!pc.data.is_empty());
    let scene = fm::SceneUpdate::decode(&got["/perception/scene"][0][..]).unwrap();
    assert!(!scene.entities.is_empty() || !scene.deletions.is_empty());

    // SIGINT ends it cleanly, with its report.
    // SAFETY: signalling our own child.
    unsafe { libc::kill(view.id() as i32, libc::SIGINT) };
    let out = view.wait_with_output().unwrap();
    let said = drain.join().unwrap();
    assert!(out.status.success(), "{said}");
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["sent"]["/tf"].as_u64().unwrap() > 0, "{v}");
    assert!(homearm(&["down", "--system", system]).status.success());
}

#[test]
fn view_refuses_a_port_in_use_or_out_of_range() {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port().to_string();
    let prefix = unique_prefix("viewport");
    let dir = Scratch::new(&prefix);
    let system = dir.0.join("system.toml");
    std::fs::write(
        &system,
        format!("[ipc]\nprefix = \"{prefix}\"\n[supervisor]\nstate_dir = \"state\"\n"),
    )
    .unwrap();
    let system = system.to_str().unwrap();
    for bad in [port.as_str(), "70000", "eighty"] {
        let out = homearm(&["view", "--system", system, "--port", bad, "--duration", "1"]);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--port") && err.lines().count() == 1, "{bad}: {err}");
        assert!(out.stdout.is_empty());
    }
}
