//! Objects over frames: nearest-neighbour association within a gate, stable ids, a position
//! history, labels voted from the detections that matched.

use std::collections::{BTreeMap, VecDeque};

use nalgebra::Vector3;

use crate::fit::Shape;
use crate::settings::TrackSettings;

/// One object seen in a frame, as the tracker takes it.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub shape: Shape,
    pub position: Vector3<f64>,
    /// The matched detection's label and score.
    pub label: Option<(String, f64)>,
}

/// A track's state.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    pub id: u32,
    pub shape: Shape,
    /// Newest last, at most `history` entries: position and stamp.
    pub history: VecDeque<(Vector3<f64>, u64)>,
    /// Consecutive frames without an observation.
    pub missed: u32,
    /// Per label: summed score and count of matched detections.
    pub votes: BTreeMap<String, (f64, u32)>,
}

impl Track {
    /// The label with the highest summed score, with its mean score.
    pub fn label(&self) -> Option<(&str, f64)> {
        self.votes
            .iter()
            .max_by(|a, b| a.1.0.total_cmp(&b.1.0))
            .map(|(l, (s, n))| (l.as_str(), s / *n as f64))
    }

    pub fn position(&self) -> Vector3<f64> {
        self.history.back().map(|h| h.0).unwrap_or_default()
    }
}

/// The tracks of one perception instance.
#[derive(Debug, Clone)]
pub struct Tracker {
    settings: TrackSettings,
    history: usize,
    next_id: u32,
    pub tracks: Vec<Track>,
}

impl Tracker {
    /// A tracker keeping `history` positions per track.
    pub fn new(settings: TrackSettings, history: usize) -> Self {
        Self {
            settings,
            history: history.max(1),
            next_id: 1,
            tracks: Vec::new(),
        }
    }

    /// Associates a frame's observations with the tracks; returns each observation's track id.
    /// Tracks unseen for more than `max_missed` frames end.
    pub fn update(&mut self, obs: &[Observation], stamp_ns: u64) -> Vec<u32> {
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (i, o) in obs.iter().enumerate() {
            for (j, t) in self.tracks.iter().enumerate() {
                let d = (t.position() - o.position).norm();
                if t.shape == o.shape && d <= self.settings.gate_m {
                    pairs.push((d, i, j));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut of_obs = vec![usize::MAX; obs.len()];
        let mut seen = vec![false; self.tracks.len()];
        for (_, i, j) in pairs {
            if of_obs[i] == usize::MAX && !seen[j] {
                of_obs[i] = j;
                seen[j] = true;
            }
        }
        for (j, t) in self.tracks.iter_mut().enumerate() {
            if !seen[j] {
                t.missed += 1;
            }
        }
        let mut ids = Vec::with_capacity(obs.len());
        for (i, o) in obs.iter().enumerate() {
            let j = if of_obs[i] == usize::MAX {
                self.tracks.push(Track {
                    id: self.next_id,
                    shape: o.shape,
                    history: VecDeque::new(),
                    missed: 0,
                    votes: BTreeMap::new(),
                });
                self.next_id += 1;
                self.tracks.len() - 1
            } else {
                of_obs[i]
            };
            let t = &mut self.tracks[j];
            t.missed = 0;
            if t.history.len() == self.history {
                t.history.pop_front();
            }
            t.history.push_back((o.position, stamp_ns));
            if let Some((label, score)) = &o.label {
                let v = t.votes.entry(label.clone()).or_insert((0.0, 0));
                v.0 += score;
                v.1 += 1;
            }
            ids.push(t.id);
        }
        let max_missed = self.settings.max_missed;
        self.tracks.retain(|t| t.missed <= max_missed);
        ids
    }

    /// A frame that gave no objects (no table, bad frame): every track misses it.
    pub fn miss_all(&mut self) {
        self.update(&[], 0);
    }

    pub fn get(&self, id: u32) -> Option<&Track> {
        self.tracks.iter().find(|t| t.id == id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(x: f64, label: Option<&str>) -> Observation {
        Observation {
            shape: Shape::Cylinder,
            position: Vector3::new(x, 0.0, 0.8),
            label: label.map(|l| (l.to_string(), 0.9)),
        }
    }

    #[test]
    fn ids_are_stable_and_tracks_end_after_missed_frames() {
        let s = TrackSettings {
            max_missed: 2,
            ..Default::default()
        };
        let mut t = Tracker::new(s, 4);
        assert_eq!(t.update(&[obs(0.5, Some("cup")), obs(0.7, None)], 1), vec![1, 2]);
        assert_eq!(
            t.update(&[obs(0.71, Some("can")), obs(0.51, None)], 2),
            vec![2, 1]
        );
        assert_eq!(t.get(1).unwrap().label(), Some(("cup", 0.9)));
        assert_eq!(t.get(1).unwrap().history.len(), 2);
        // A jump beyond the gate is a new object.
        assert_eq!(t.update(&[obs(0.9, None)], 3), vec![3]);
        t.miss_all();
        assert_eq!(t.tracks.len(), 3);
        t.miss_all();
        // Tracks 1 and 2 have now missed three frames.
        assert_eq!(t.tracks.iter().map(|k| k.id).collect::<Vec<_>>(), vec![3]);
        for k in 0..6 {
            t.update(&[obs(0.9, None)], 10 + k);
        }
        assert_eq!(t.get(3).unwrap().history.len(), 4);
    }
}
