//! `homearm export`: a recording's `homearm-repr-c` channels kept as they are (replay needs
//! them), with the view channels ([`crate::view`]) derived from them beside, so the file opens
//! in Foxglove. `homearm record --view` writes the same channels live through [`ViewChannels`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::InputError;
use crate::recording::{self, McapWriter, RecordingError};
use crate::view::{Deriver, View, ViewMessage};

/// The view channels of one MCAP being written, added as they are first used.
#[derive(Default)]
pub struct ViewChannels {
    ids: BTreeMap<View, u16>,
    /// Messages written per view topic.
    pub written: BTreeMap<String, u64>,
}

impl ViewChannels {
    /// Writes `m` (logged at `log_time`, the source message's) with `sequence`.
    pub(crate) fn write(
        &mut self,
        w: &mut McapWriter,
        m: &ViewMessage,
        log_time: u64,
        sequence: u32,
    ) -> Result<(), mcap::McapError> {
        let id = match self.ids.get(&m.view) {
            Some(id) => *id,
            None => {
                let s = m.view.schema();
                let sid = w.add_schema(&s.name, &s.encoding, &s.data)?;
                let id = w.add_channel(sid, m.view.topic(), &s.message_encoding, &BTreeMap::new())?;
                self.ids.insert(m.view, id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence,
            log_time,
            publish_time: m.stamp_ns,
        };
        w.write_to_known_channel(&header, &m.data)?;
        *self.written.entry(m.view.topic().to_string()).or_default() += 1;
        Ok(())
    }
}

/// What an export wrote.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ExportSummary {
    pub file: PathBuf,
    pub input: PathBuf,
    /// repr-c messages copied.
    pub copied: u64,
    /// Derived messages per view topic.
    pub views: BTreeMap<String, u64>,
    /// Messages of viewed topics left out, by topic and reason.
    pub skipped: BTreeMap<String, u64>,
}

impl std::fmt::Display for ExportSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "exported {} to {}: {} recorded messages kept, {} derived on {} view topics",
            self.input.display(),
            self.file.display(),
            self.copied,
            self.views.values().sum::<u64>(),
            self.views.len()
        )?;
        for (topic, n) in &self.views {
            writeln!(f, "  {topic}: {n}")?;
        }
        for (why, n) in &self.skipped {
            writeln!(f, "  left out: {why} ({n})")?;
        }
        Ok(())
    }
}

/// Why an export failed: the input is bad (exit 2), or the output could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Input(#[from] InputError),
    #[error(transparent)]
    Output(#[from] RecordingError),
}

/// Exports `input` to `out` (complete or not at all) with `deriver` (the recorded robot's).
pub fn export(input: &Path, out: &Path, deriver: &mut Deriver) -> Result<ExportSummary, ExportError> {
    let mut summary = ExportSummary {
        file: out.to_path_buf(),
        input: input.to_path_buf(),
        ..Default::default()
    };
    let mut views = ViewChannels::default();
    let written = recording::write_complete(out, |tmp, output| {
        let w = &mut output.w;
        let mut channels = BTreeMap::new();
        let (mut seq, mut seen) = (0u32, 0usize);
        let mut write_error = None;
        let read = recording::for_each_mcap_message(input, |m| {
            seen += 1;
            let Some(rec) = recording::checked(&m, seen - 1)? else {
                return Ok(()); // an earlier export's views: derived again
            };
            let derived = deriver
                .derive(recording::strip_prefix(&rec.topic), &rec.data, rec.log_time)
                .map_err(|e| e.to_string())?;
            let mut put = || -> Result<(), mcap::McapError> {
                let id = recording::channel_for(w, &mut channels, &rec)?;
                seq = seq.wrapping_add(1);
                let header = mcap::records::MessageHeader {
                    channel_id: id,
                    sequence: seq,
                    log_time: rec.log_time,
                    publish_time: rec.publish_time,
                };
                w.write_to_known_channel(&header, &rec.data)?;
                for v in &derived {
                    seq = seq.wrapping_add(1);
                    views.write(w, v, rec.log_time, seq)?;
                }
                Ok(())
            };
            put().map_err(|e| {
                let text = e.to_string();
                write_error = Some(e);
                text
            })?;
            summary.copied += 1;
            Ok(())
        });
        match (read, write_error) {
            (_, Some(e)) => Err(RecordingError::mcap(tmp)(e)),
            (Err(e), None) => Err(RecordingError::Input(e)),
            (Ok(()), None) => Ok(()),
        }
    });
    match written {
        Err(RecordingError::Input(e)) => return Err(ExportError::Input(e)),
        w => w?,
    }
    summary.views = views.written;
    summary.skipped = deriver.skipped.clone();
    Ok(summary)
}
