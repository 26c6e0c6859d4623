//! One checkpoint type for every trainer (mapper, PPO): a folder with `state.json` (the
//! trainer's counters and settings, serde) beside weight and optimiser files. A save writes a
//! complete new folder `<dir>.tmp` and swaps it in by two renames, so a kill at any moment leaves
//! either the previous checkpoint (`<dir>`, or `<dir>.old` between the renames) or the new one
//! whole; [`Checkpoint::resume_point`] finds it.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::Serialize;

/// The name of the trainer state inside a checkpoint.
pub const STATE_FILE: &str = "state.json";

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint '{path}': {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("checkpoint '{path}': not a readable trainer state: {source}")]
    State {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("checkpoint '{path}': no {STATE_FILE} (nothing to resume)")]
    Missing { path: PathBuf },
}

fn io(path: &Path, source: std::io::Error) -> CheckpointError {
    CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// A checkpoint folder.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    dir: PathBuf,
}

/// The folder being written by [`Checkpoint::save`].
pub struct CheckpointWriter {
    tmp: PathBuf,
    current: Option<PathBuf>,
}

impl CheckpointWriter {
    /// The folder to write into (`<dir>.tmp`).
    pub fn dir(&self) -> &Path {
        &self.tmp
    }
    /// Where `file` goes in the new checkpoint.
    pub fn path(&self, file: &str) -> PathBuf {
        self.tmp.join(file)
    }
    /// Write the trainer state.
    pub fn state<S: Serialize>(&self, state: &S) -> Result<(), CheckpointError> {
        let p = self.path(STATE_FILE);
        let text =
            serde_json::to_string_pretty(state).map_err(|source| CheckpointError::State {
                path: p.clone(),
                source,
            })?;
        std::fs::write(&p, text).map_err(|e| io(&p, e))
    }
    /// Carry `file` over unchanged from the checkpoint being replaced (nothing if it has none).
    pub fn carry(&self, file: &str) -> Result<(), CheckpointError> {
        if let Some(cur) = &self.current {
            let from = cur.join(file);
            if from.is_file() {
                std::fs::copy(&from, self.path(file)).map_err(|e| io(&from, e))?;
            }
        }
        Ok(())
    }
}

impl Checkpoint {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Checkpoint { dir: dir.into() }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn sibling(&self, ext: &str) -> PathBuf {
        let mut name = self.dir.file_name().unwrap_or_default().to_os_string();
        name.push(".");
        name.push(ext);
        self.dir.with_file_name(name)
    }

    /// The complete checkpoint on disk: `<dir>`, or `<dir>.old` when a kill fell between the
    /// two renames of a save; `None` when there is none.
    pub fn resume_point(&self) -> Option<PathBuf> {
        [self.dir.clone(), self.sibling("old")]
            .into_iter()
            .find(|d| d.join(STATE_FILE).is_file())
    }

    /// Read the trainer state of the checkpoint at `resume_point`.
    pub fn read_state<S: DeserializeOwned>(&self) -> Result<(PathBuf, S), CheckpointError> {
        let dir = self
            .resume_point()
            .ok_or_else(|| CheckpointError::Missing {
                path: self.dir.clone(),
            })?;
        let p = dir.join(STATE_FILE);
        let text = std::fs::read_to_string(&p).map_err(|e| io(&p, e))?;
        let s = serde_json::from_str(&text).map_err(|source| CheckpointError::State {
            path: p.clone(),
            source,
        })?;
        Ok((dir, s))
    }

    /// Write a new checkpoint with `fill` (which writes every file into the writer's folder,
    /// carrying over what did not change), then swap it in.
    pub fn save<E: From<CheckpointError>>(
        &self,
        fill: impl FnOnce(&CheckpointWriter) -> Result<(), E>,
    ) -> Result<(), E> {
        let tmp = self.sibling("tmp");
        let old = self.sibling("old");
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
        let w = CheckpointWriter {
            tmp: tmp.clone(),
            current: self.resume_point(),
        };
        fill(&w)?;
        let _ = std::fs::remove_dir_all(&old);
        if self.dir.exists() {
            std::fs::rename(&self.dir, &old).map_err(|e| io(&self.dir, e))?;
        }
        std::fs::rename(&tmp, &self.dir).map_err(|e| io(&self.dir, e))?;
        let _ = std::fs::remove_dir_all(&old);
        Ok(())
    }

    /// Remove the checkpoint (a fresh run must not mix with an old one).
    pub fn clear(&self) {
        for d in [self.dir.clone(), self.sibling("old"), self.sibling("tmp")] {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_save_replaces_the_whole_folder_and_carries_what_it_is_told() {
        let root = tempfile::tempdir().unwrap();
        let ck = Checkpoint::new(root.path().join("checkpoint"));
        assert!(ck.resume_point().is_none());
        ck.save(|w| -> Result<(), CheckpointError> {
            w.state(&1u32)?;
            std::fs::write(w.path("best.bin"), b"best").unwrap();
            std::fs::write(w.path("net.bin"), b"net1").unwrap();
            Ok(())
        })
        .unwrap();
        ck.save(|w| -> Result<(), CheckpointError> {
            w.state(&2u32)?;
            w.carry("best.bin")?;
            Ok(())
        })
        .unwrap();
        let (dir, s): (_, u32) = ck.read_state().unwrap();
        assert_eq!(s, 2);
        assert_eq!(std::fs::read(dir.join("best.bin")).unwrap(), b"best");
        assert!(!dir.join("net.bin").exists(), "files not carried are gone");
    }

    #[test]
    fn a_kill_between_the_renames_resumes_from_the_old_folder() {
        let root = tempfile::tempdir().unwrap();
        let ck = Checkpoint::new(root.path().join("checkpoint"));
        ck.save(|w| w.state(&7u32)).unwrap();
        // The state a kill after the first rename leaves: only <dir>.old.
        std::fs::rename(ck.dir(), root.path().join("checkpoint.old")).unwrap();
        let (_, s): (_, u32) = ck.read_state().unwrap();
        assert_eq!(s, 7);
        ck.clear();
        assert!(ck.resume_point().is_none());
        assert!(matches!(
            ck.read_state::<u32>(),
            Err(CheckpointError::Missing { .. })
        ));
    }

    #[test]
    fn a_corrupt_state_is_an_error_naming_the_file() {
        let root = tempfile::tempdir().unwrap();
        let ck = Checkpoint::new(root.path().join("ck"));
        ck.save(|w| w.state(&1u32)).unwrap();
        std::fs::write(ck.dir().join(STATE_FILE), "{").unwrap();
        let e = ck.read_state::<u32>().unwrap_err();
        assert!(e.to_string().contains("state.json"), "{e}");
    }
}
