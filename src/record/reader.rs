//! Reading JSON messages back from an MCAP file.

use std::path::Path;

use super::RecordError;

#[derive(Debug, Clone)]
pub struct RecordedMessage {
    pub topic: String,
    pub schema: String,
    pub log_time: u64,
    pub data: serde_json::Value,
}

/// All messages of the file in log order, optionally only those of `topics`.
pub fn read_messages(
    path: &Path,
    topics: Option<&[&str]>,
) -> Result<Vec<RecordedMessage>, RecordError> {
    let p = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| RecordError::Io {
        path: p.clone(),
        source,
    })?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| RecordError::Mcap {
        path: p.clone(),
        source: e,
    })?;
    let mut out = Vec::new();
    for m in stream {
        let m = m.map_err(|e| RecordError::Mcap {
            path: p.clone(),
            source: e,
        })?;
        let topic = m.channel.topic.clone();
        if let Some(t) = topics {
            if !t.contains(&topic.as_str()) {
                continue;
            }
        }
        let data = serde_json::from_slice(&m.data).map_err(|e| RecordError::BadMessage {
            path: p.clone(),
            topic: topic.clone(),
            source: e,
        })?;
        let schema = m
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default();
        out.push(RecordedMessage {
            topic,
            schema,
            log_time: m.log_time,
            data,
        });
    }
    Ok(out)
}
