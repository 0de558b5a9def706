//! A stand-in service for tests: publishes pings (some deliberately invalid) or listens to them,
//! with the real runtime (heartbeat, WaitSet loop, signal handling, invalid-message counting).
//!
//! `homearm-standin talk [--invalid-every N] [--rate-hz R] [--count N]`, `homearm-standin listen` or
//! `homearm-standin relay` (answers each ping with `relay_step`, deterministically).

use std::time::Duration;

use homearm_ipc_types::Source;
use homearm_ipc_types::system::Ping;
use homearm_runtime::{Control, ENV_SERVICE_NAME, IpcConfig, LoopMode, Runtime, run_loop};

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let role = args.get(1).cloned().unwrap_or_default();
    let ipc = IpcConfig::from_env("standin");
    let name = std::env::var(ENV_SERVICE_NAME).unwrap_or_else(|_| format!("standin-{role}"));
    let mut rt = match Runtime::new(&ipc, &name, Source::Tool, 0) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("{name}: {e}");
            return std::process::ExitCode::from(1);
        }
    };
    // As a warm spare (the supervisor's), wait to be promoted, like every service (its ports
    // are opened after: the stand-in's roles need no input handed over).
    match rt.await_promotion() {
        Ok(homearm_runtime::standby::Standby::Dismissed) => return std::process::ExitCode::SUCCESS,
        Ok(_) => {}
        Err(e) => {
            eprintln!("{name}: {e}");
            return std::process::ExitCode::from(1);
        }
    }
    let result = match role.as_str() {
        "talk" => {
            let every: u64 = arg(&args, "--invalid-every")
                .and_then(|v| v.parse().ok())
                .unwrap_or(0);
            let rate: f64 = arg(&args, "--rate-hz")
                .and_then(|v| v.parse().ok())
                .unwrap_or(100.0);
            let count: u64 = arg(&args, "--count")
                .and_then(|v| v.parse().ok())
                .unwrap_or(u64::MAX);
            let publisher = rt.publisher::<Ping>(&rt.names.ping()).expect("ping publisher");
            let mut n = 0u64;
            run_loop(
                &rt,
                &[],
                Some(Duration::from_secs_f64(1.0 / rate)),
                LoopMode::WaitSet,
                |ticked| {
                    if ticked {
                        n += 1;
                        publisher.publish(&rt.clock, 0, |p| {
                            p.payload[0] = n;
                            if every > 0 && n.is_multiple_of(every) {
                                p.header.source = 99;
                            }
                        })?;
                    }
                    Ok(if n >= count {
                        Control::Stop
                    } else {
                        Control::Continue
                    })
                },
            )
        }
        "relay" => {
            // Deterministic: stamps come from a sim clock set to each ping's stamp, so replaying
            // the recorded pings reproduces the pongs.
            let sim = homearm_runtime::Clock::sim(0);
            let sub = rt.subscriber::<Ping>(&rt.names.ping()).expect("ping subscriber");
            let publisher = rt.publisher::<Ping>(&rt.names.pong()).expect("pong publisher");
            run_loop(&rt, &[&sub], None, LoopMode::WaitSet, |_| {
                let mut pings = Vec::new();
                sub.receive(|p| pings.push(*p))?;
                for ping in pings {
                    sim.advance_to(ping.header.stamp_ns);
                    publisher.publish(&sim, ping.header.stamp_ns, |pong| {
                        homearm_e2e::relay_step(&ping, pong)
                    })?;
                }
                Ok(Control::Continue)
            })
        }
        "listen" => {
            let sub = rt.subscriber::<Ping>(&rt.names.ping()).expect("ping subscriber");
            run_loop(&rt, &[&sub], None, LoopMode::WaitSet, |_| {
                sub.receive(|_| {})?;
                Ok(Control::Continue)
            })
        }
        other => {
            eprintln!("unknown role '{other}': talk | listen | relay");
            return std::process::ExitCode::from(2);
        }
    };
    match result {
        Ok(reason) => {
            eprintln!("{name}: stopped ({reason:?})");
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{name}: {e}");
            std::process::ExitCode::from(1)
        }
    }
}
