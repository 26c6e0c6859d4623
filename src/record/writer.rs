//! Atomic MCAP writer for JSON-encoded channels.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use super::{nanos, RecordError};

pub type ChannelId = u16;

/// An MCAP file being written. Nothing appears at `path` until [`McapLog::finish`].
pub struct McapLog {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    path: PathBuf,
    tmp: PathBuf,
    schemas: HashMap<String, u16>,
    channels: HashMap<String, ChannelId>,
    sequence: u32,
}

impl McapLog {
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        let tmp = PathBuf::from(format!("{}.tmp", path.display()));
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| RecordError::Io {
                path: dir.display().to_string(),
                source,
            })?;
        }
        let file = File::create(&tmp).map_err(|source| RecordError::Io {
            path: tmp.display().to_string(),
            source,
        })?;
        let writer = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("calm ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .create(BufWriter::new(file))
            .map_err(|e| RecordError::Mcap {
                path: tmp.display().to_string(),
                source: e,
            })?;
        Ok(McapLog {
            writer: Some(writer),
            path: path.to_path_buf(),
            tmp,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            sequence: 0,
        })
    }

    fn err(&self, source: mcap::McapError) -> RecordError {
        RecordError::Mcap {
            path: self.tmp.display().to_string(),
            source,
        }
    }

    /// Register (once) a JSON channel with a JSON schema; returns its id.
    pub fn channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: &serde_json::Value,
    ) -> Result<ChannelId, RecordError> {
        if let Some(id) = self.channels.get(topic) {
            return Ok(*id);
        }
        let w = self.writer.as_mut().expect("writer open");
        let sid = match self.schemas.get(schema_name) {
            Some(s) => *s,
            None => {
                let data = serde_json::to_vec(schema).expect("schema serialises");
                let s = w
                    .add_schema(schema_name, "jsonschema", &data)
                    .map_err(|e| RecordError::Mcap {
                        path: self.tmp.display().to_string(),
                        source: e,
                    })?;
                self.schemas.insert(schema_name.to_string(), s);
                s
            }
        };
        let w = self.writer.as_mut().expect("writer open");
        let id = w
            .add_channel(sid, topic, "json", &BTreeMap::new())
            .map_err(|e| RecordError::Mcap {
                path: self.tmp.display().to_string(),
                source: e,
            })?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    /// Write one message stamped with its sample time `t` (s).
    pub fn write<T: serde::Serialize>(
        &mut self,
        channel: ChannelId,
        t: f64,
        msg: &T,
    ) -> Result<(), RecordError> {
        let data = serde_json::to_vec(msg).map_err(|source| RecordError::Encode {
            path: self.tmp.display().to_string(),
            source,
        })?;
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: nanos(t),
            publish_time: nanos(t),
        };
        let res = self
            .writer
            .as_mut()
            .expect("writer open")
            .write_to_known_channel(&header, &data);
        res.map_err(|e| self.err(e))
    }

    /// Close the file and move it into place.
    pub fn finish(mut self) -> Result<PathBuf, RecordError> {
        let mut w = self.writer.take().expect("writer open");
        w.finish().map_err(|e| self.err(e))?;
        drop(w);
        std::fs::rename(&self.tmp, &self.path).map_err(|source| RecordError::Io {
            path: self.path.display().to_string(),
            source,
        })?;
        Ok(self.path.clone())
    }
}

impl Drop for McapLog {
    fn drop(&mut self) {
        // An unfinished log (error or panic) leaves no partial file behind.
        if self.writer.is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}
