//! `homearm latency live` and `homearm latency FILE.mcap`: per-topic rate, period jitter and
//! missed periods, and per-hop latency, from the message headers.

use std::collections::BTreeMap;

use hdrhistogram::Histogram;
use homearm_ipc_types::Header;
use serde_json::{Value, json};

/// One message as seen by a recorder or a live tap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Observation {
    pub recv_ns: u64,
    pub header: Header,
}

/// A period is missed when the gap between two messages exceeds this many nominal periods.
const MISSED_FACTOR: f64 = 1.5;

fn hist() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 3_600_000_000_000, 3).expect("valid histogram bounds")
}

fn us(h: &Histogram<u64>, q: f64) -> f64 {
    h.value_at_quantile(q) as f64 / 1000.0
}

/// Statistics of one topic's messages: per publisher (process), then combined: message and rate
/// totals, the worst publisher's jitter, the sum of missed periods.
pub fn topic_stats(obs: &[Observation]) -> Value {
    let mut by_pub: BTreeMap<u32, Vec<Observation>> = BTreeMap::new();
    for o in obs {
        by_pub.entry(o.header.publisher_pid).or_default().push(*o);
    }
    let per: Vec<Value> = by_pub.values().map(|v| stream_stats(v)).collect();
    let sum = |k: &str| per.iter().map(|p| p[k].as_f64().unwrap_or(0.0)).sum::<f64>();
    json!({
        "messages": obs.len(),
        "publishers": per.len(),
        "rate_hz": sum("rate_hz"),
        "period_jitter_p99_us": per.iter().map(|p| p["period_jitter_p99_us"].as_f64().unwrap_or(0.0)).fold(0.0, f64::max),
        "missed_periods": sum("missed_periods") as u64,
    })
}

/// Statistics of one publisher's stream.
fn stream_stats(obs: &[Observation]) -> Value {
    let mut stamps: Vec<u64> = obs.iter().map(|o| o.header.stamp_ns).collect();
    stamps.sort_unstable();
    let n = stamps.len();
    let periods: Vec<u64> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
    let (rate_hz, jitter_p99_us, missed) = if periods.is_empty() {
        (0.0, 0.0, 0)
    } else {
        let mut sorted = periods.clone();
        sorted.sort_unstable();
        let nominal = sorted[sorted.len() / 2].max(1);
        let mut jitter = hist();
        let mut missed = 0u64;
        for &p in &periods {
            let _ = jitter.record(p.abs_diff(nominal).max(1));
            let ratio = p as f64 / nominal as f64;
            if ratio > MISSED_FACTOR {
                missed += (ratio.round() as u64).saturating_sub(1).max(1);
            }
        }
        let span = (stamps[n - 1] - stamps[0]) as f64 * 1e-9;
        ((n - 1) as f64 / span.max(1e-9), us(&jitter, 0.99), missed)
    };
    json!({
        "messages": n,
        "rate_hz": rate_hz,
        "period_jitter_p99_us": jitter_p99_us,
        "missed_periods": missed,
    })
}

/// The whole `latency live` document from observations per topic.
pub fn analyze(by_topic: &BTreeMap<String, Vec<Observation>>) -> Value {
    let mut topics = serde_json::Map::new();
    let mut hops = Vec::new();
    for (topic, obs) in by_topic {
        topics.insert(topic.clone(), topic_stats(obs));
        let mut transport = hist();
        let mut derived = hist();
        for o in obs {
            let _ = transport.record(o.recv_ns.saturating_sub(o.header.stamp_ns).max(1));
            let src = o.header.source_stamp_ns;
            if src != 0 && src != o.header.stamp_ns && src < o.header.stamp_ns {
                let _ = derived.record((o.header.stamp_ns - src).max(1));
            }
        }
        if !transport.is_empty() {
            hops.push(json!({
                "from": format!("{topic} publish"),
                "to": format!("{topic} receive"),
                "p50_us": us(&transport, 0.5),
                "p99_us": us(&transport, 0.99),
                "messages": transport.len(),
            }));
        }
        if !derived.is_empty() {
            hops.push(json!({
                "from": "sensor data",
                "to": format!("{topic} publish"),
                "p50_us": us(&derived, 0.5),
                "p99_us": us(&derived, 0.99),
                "messages": derived.len(),
            }));
        }
    }
    json!({"topics": topics, "hops": hops})
}

/// Human-readable form of [`analyze`]'s document.
pub fn text(v: &Value) -> String {
    let mut s = format!(
        "{:44} {:>9} {:>10} {:>12} {:>7}\n",
        "topic", "messages", "rate Hz", "jitter p99", "missed"
    );
    for (t, x) in v["topics"].as_object().into_iter().flatten() {
        s.push_str(&format!(
            "{t:44} {:>9} {:>10.1} {:>9.0} us {:>7}\n",
            x["messages"],
            x["rate_hz"].as_f64().unwrap_or(0.0),
            x["period_jitter_p99_us"].as_f64().unwrap_or(0.0),
            x["missed_periods"]
        ));
    }
    s.push_str(&format!("\n{:60} {:>10} {:>10}\n", "hop", "p50 us", "p99 us"));
    for h in v["hops"].as_array().into_iter().flatten() {
        s.push_str(&format!(
            "{:60} {:>10.1} {:>10.1}\n",
            format!(
                "{} -> {}",
                h["from"].as_str().unwrap_or(""),
                h["to"].as_str().unwrap_or("")
            ),
            h["p50_us"].as_f64().unwrap_or(0.0),
            h["p99_us"].as_f64().unwrap_or(0.0)
        ));
    }
    s
}
