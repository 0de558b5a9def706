//! `homearm latency live` and `homearm latency FILE.mcap`: per-topic rate, period jitter and
//! missed periods, and per-hop latency, from the message headers.

use std::collections::BTreeMap;
use std::fmt;

use hdrhistogram::Histogram;
use homearm_ipc_types::Header;
use serde::Serialize;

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

/// One topic's traffic: message and rate totals over its publishers, the worst publisher's
/// period jitter, the sum of missed periods.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TopicStats {
    pub messages: usize,
    pub publishers: usize,
    pub rate_hz: f64,
    pub period_jitter_p99_us: f64,
    pub missed_periods: u64,
}

/// One publisher's stream of a topic.
#[derive(Debug, Clone, Copy, PartialEq)]
struct StreamStats {
    rate_hz: f64,
    period_jitter_p99_us: f64,
    missed_periods: u64,
}

/// A hop's latency: from a topic's publish to its receive, or from the sensor data a message
/// derives from to its publish.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Hop {
    pub from: String,
    pub to: String,
    pub p50_us: f64,
    pub p99_us: f64,
    pub messages: u64,
}

/// `homearm latency live` and `homearm latency FILE.mcap`: every topic's traffic, every hop.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrafficReport {
    pub topics: BTreeMap<String, TopicStats>,
    pub hops: Vec<Hop>,
}

/// Statistics of one topic's messages: per publisher (process), then combined.
pub fn topic_stats(obs: &[Observation]) -> TopicStats {
    let mut by_pub: BTreeMap<u32, Vec<Observation>> = BTreeMap::new();
    for o in obs {
        by_pub.entry(o.header.publisher_pid).or_default().push(*o);
    }
    let per: Vec<StreamStats> = by_pub.values().map(|v| stream_stats(v)).collect();
    TopicStats {
        messages: obs.len(),
        publishers: per.len(),
        rate_hz: per.iter().map(|p| p.rate_hz).sum(),
        period_jitter_p99_us: per.iter().map(|p| p.period_jitter_p99_us).fold(0.0, f64::max),
        missed_periods: per.iter().map(|p| p.missed_periods).sum(),
    }
}

/// Statistics of one publisher's stream.
fn stream_stats(obs: &[Observation]) -> StreamStats {
    let mut stamps: Vec<u64> = obs.iter().map(|o| o.header.stamp_ns).collect();
    stamps.sort_unstable();
    let n = stamps.len();
    let periods: Vec<u64> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
    if periods.is_empty() {
        return StreamStats {
            rate_hz: 0.0,
            period_jitter_p99_us: 0.0,
            missed_periods: 0,
        };
    }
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
    StreamStats {
        rate_hz: (n - 1) as f64 / span.max(1e-9),
        period_jitter_p99_us: us(&jitter, 0.99),
        missed_periods: missed,
    }
}

fn hop(from: String, to: String, h: &Histogram<u64>) -> Hop {
    Hop {
        from,
        to,
        p50_us: us(h, 0.5),
        p99_us: us(h, 0.99),
        messages: h.len(),
    }
}

/// The whole traffic report from observations per topic.
pub fn analyze(by_topic: &BTreeMap<String, Vec<Observation>>) -> TrafficReport {
    let mut topics = BTreeMap::new();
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
            hops.push(hop(
                format!("{topic} publish"),
                format!("{topic} receive"),
                &transport,
            ));
        }
        if !derived.is_empty() {
            // A real-time sim's joint states derive from the step that started at their source
            // stamp: this hop is the sim step's cost (joints, hands, physics, sensors).
            let from = if topic.ends_with("sim/joint_state") {
                "sim step start"
            } else {
                "sensor data"
            };
            hops.push(hop(from.into(), format!("{topic} publish"), &derived));
        }
    }
    TrafficReport { topics, hops }
}

impl fmt::Display for TrafficReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{:44} {:>9} {:>10} {:>12} {:>7}",
            "topic", "messages", "rate Hz", "jitter p99", "missed"
        )?;
        for (t, x) in &self.topics {
            writeln!(
                f,
                "{t:44} {:>9} {:>10.1} {:>9.0} us {:>7}",
                x.messages, x.rate_hz, x.period_jitter_p99_us, x.missed_periods
            )?;
        }
        writeln!(f, "\n{:60} {:>10} {:>10}", "hop", "p50 us", "p99 us")?;
        for h in &self.hops {
            writeln!(
                f,
                "{:60} {:>10.1} {:>10.1}",
                format!("{} -> {}", h.from, h.to),
                h.p50_us,
                h.p99_us
            )?;
        }
        Ok(())
    }
}
