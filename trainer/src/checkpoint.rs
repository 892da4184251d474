//! Checkpoints: a versioned binary file with a JSON header naming every tensor and its shape.
//!
//! Layout (all integers little-endian):
//! `b"TENDERCK"` · format version `u32` · header length `u32` · header (JSON, [`CheckpointHeader`]) ·
//! the tensors' `f32` values back to back in header order · CRC-32 `u32` of everything before it.
//! A policy file holds only `actor.*` tensors; a training checkpoint also holds the critic, the curiosity
//! modules and the optimizers' moments (`optimizer.*`), so that `--from` continues exactly.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::nn::{Adam, Module, Param};
use crate::poca::{Hyperparameters, Networks};

pub const MAGIC: &[u8; 8] = b"TENDERCK";
pub const FORMAT_VERSION: u32 = 1;

#[derive(Debug, Error)]
pub enum CheckpointError {
    /// (The I/O error is part of the message, not a `source`: error reports would print it twice.)
    #[error("checkpoint {path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("checkpoint {path}: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error(
        "checkpoint {path}: tensor `{tensor}` has shape {found:?}, the network expects {expected:?}"
    )]
    Shape {
        path: PathBuf,
        tensor: String,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
    #[error(
        "checkpoint {path}: tensor `{tensor}` is missing (file holds {available} tensors{hint})"
    )]
    Missing {
        path: PathBuf,
        tensor: String,
        available: usize,
        hint: String,
    },
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TensorInfo {
    pub name: String,
    pub shape: Vec<usize>,
}

/// What a checkpoint says about itself.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CheckpointHeader {
    pub format_version: u32,
    /// Scenario name the weights were trained on.
    pub scenario: String,
    /// Curriculum stage (1: one worker and one station; 2: the full team).
    pub stage: u32,
    /// Roles whose actors the file holds.
    pub roles: Vec<String>,
    pub agent_steps: u64,
    pub updates: u64,
    pub seed: u64,
    pub critic_max_agents: f32,
    pub curiosity_updates: u64,
    /// Adam step counters (policy, curiosity worker, curiosity station), when optimizer state is included.
    pub optimizer_steps: Option<[u64; 3]>,
    pub hyperparameters: Option<Hyperparameters>,
    /// Index of the coverage goal reached by the curriculum (`Hyperparameters::coverage_goals`), for resuming.
    #[serde(default)]
    pub coverage_goal_level: usize,
    pub tensors: Vec<TensorInfo>,
}

impl CheckpointHeader {
    /// How the actors were trained to act (older files: a decision every step, `clamp3`).
    pub fn acting(&self) -> crate::planner::Acting {
        match &self.hyperparameters {
            Some(h) => crate::planner::Acting::of(h),
            None => crate::planner::Acting {
                decision_period: 1,
                mapping: crate::nets::ActionMapping::Clamp3,
                observation: tender_world::ObservationOptions::default(),
            },
        }
    }
}

fn format_error(path: &Path, reason: String) -> CheckpointError {
    CheckpointError::Format {
        path: path.to_path_buf(),
        reason,
    }
}

/// A checkpoint in memory.
#[derive(Clone, Debug)]
pub struct Checkpoint {
    pub header: CheckpointHeader,
    pub tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    /// Where it was read from (for error messages).
    pub path: PathBuf,
}

/// Training progress recorded alongside the weights.
#[derive(Clone, Debug)]
pub struct CheckpointMeta {
    pub scenario: String,
    pub stage: u32,
    pub agent_steps: u64,
    pub updates: u64,
    pub seed: u64,
    pub hyperparameters: Option<Hyperparameters>,
    pub coverage_goal_level: usize,
}

fn collect(module: &mut dyn Module, prefix: &str, out: &mut Vec<(String, Vec<usize>, Vec<f32>)>) {
    module.visit(prefix, &mut |name, p| {
        let name = if prefix.is_empty() {
            name.trim_start_matches('.').to_string()
        } else {
            name.to_string()
        };
        out.push((name, p.shape.clone(), p.value.clone()))
    });
}

fn adam_tensors(
    adam: &Adam,
    names: &[(String, Vec<usize>)],
    label: &str,
    out: &mut Vec<(String, Vec<usize>, Vec<f32>)>,
) {
    for (i, (name, shape)) in names.iter().enumerate() {
        let len = shape.iter().product::<usize>();
        let first = adam.first.get(i).cloned().unwrap_or_else(|| vec![0.0; len]);
        let second = adam
            .second
            .get(i)
            .cloned()
            .unwrap_or_else(|| vec![0.0; len]);
        out.push((
            format!("optimizer.{label}.first.{name}"),
            shape.clone(),
            first,
        ));
        out.push((
            format!("optimizer.{label}.second.{name}"),
            shape.clone(),
            second,
        ));
    }
}

fn names_of(module: &mut dyn Module, prefix: &str) -> Vec<(String, Vec<usize>)> {
    let mut out = Vec::new();
    module.visit(prefix, &mut |name, p| {
        out.push((name.to_string(), p.shape.clone()))
    });
    out
}

impl Checkpoint {
    /// Everything needed to continue training.
    pub fn training(nets: &mut Networks, meta: CheckpointMeta) -> Checkpoint {
        let mut list = Vec::new();
        collect(&mut nets.actors[0], "actor.worker", &mut list);
        collect(&mut nets.actors[1], "actor.station", &mut list);
        collect(&mut nets.critic, "critic", &mut list);
        collect(&mut nets.curiosity[0], "curiosity.worker", &mut list);
        collect(&mut nets.curiosity[1], "curiosity.station", &mut list);
        let mut policy_names = names_of(&mut nets.actors[0], "actor.worker");
        policy_names.extend(names_of(&mut nets.actors[1], "actor.station"));
        policy_names.extend(names_of(&mut nets.critic, "critic"));
        adam_tensors(&nets.optimizer, &policy_names, "policy", &mut list);
        let names = names_of(&mut nets.curiosity[0], "curiosity.worker");
        adam_tensors(
            &nets.curiosity_optimizers[0],
            &names,
            "curiosity_worker",
            &mut list,
        );
        let names = names_of(&mut nets.curiosity[1], "curiosity.station");
        adam_tensors(
            &nets.curiosity_optimizers[1],
            &names,
            "curiosity_station",
            &mut list,
        );
        let steps = [
            nets.optimizer.step,
            nets.curiosity_optimizers[0].step,
            nets.curiosity_optimizers[1].step,
        ];
        Self::assemble(
            list,
            meta,
            nets.critic.max_agents,
            nets.curiosity_updates,
            Some(steps),
        )
    }

    /// Every parameter of a module that names its tensors itself (e.g. the centralized-PPO networks).
    pub fn from_module(module: &mut dyn Module, meta: CheckpointMeta) -> Checkpoint {
        let mut list = Vec::new();
        collect(module, "", &mut list);
        Self::assemble(list, meta, 0.0, 0, None)
    }

    /// Only the actors: what `--planner learned` needs.
    pub fn policy(nets: &mut Networks, meta: CheckpointMeta) -> Checkpoint {
        let mut list = Vec::new();
        collect(&mut nets.actors[0], "actor.worker", &mut list);
        collect(&mut nets.actors[1], "actor.station", &mut list);
        Self::assemble(
            list,
            meta,
            nets.critic.max_agents,
            nets.curiosity_updates,
            None,
        )
    }

    fn assemble(
        list: Vec<(String, Vec<usize>, Vec<f32>)>,
        meta: CheckpointMeta,
        max_agents: f32,
        curiosity_updates: u64,
        optimizer_steps: Option<[u64; 3]>,
    ) -> Checkpoint {
        let header = CheckpointHeader {
            format_version: FORMAT_VERSION,
            scenario: meta.scenario,
            stage: meta.stage,
            roles: vec!["worker".into(), "station".into()],
            agent_steps: meta.agent_steps,
            updates: meta.updates,
            seed: meta.seed,
            critic_max_agents: max_agents,
            curiosity_updates,
            optimizer_steps,
            hyperparameters: meta.hyperparameters,
            coverage_goal_level: meta.coverage_goal_level,
            tensors: list
                .iter()
                .map(|(n, s, _)| TensorInfo {
                    name: n.clone(),
                    shape: s.clone(),
                })
                .collect(),
        };
        let tensors = list.into_iter().map(|(n, s, v)| (n, (s, v))).collect();
        Checkpoint {
            header,
            tensors,
            path: PathBuf::new(),
        }
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let header = serde_json::to_vec(&self.header).expect("header serializes");
        let mut bytes = Vec::new();
        bytes.extend_from_slice(MAGIC);
        bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        bytes.extend_from_slice(&(header.len() as u32).to_le_bytes());
        bytes.extend_from_slice(&header);
        for info in &self.header.tensors {
            for v in &self.tensors[&info.name].1 {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        let crc = crc32fast::hash(&bytes);
        bytes.extend_from_slice(&crc.to_le_bytes());
        bytes
    }

    /// Writes atomically: a temporary file next to `path`, then a rename.
    pub fn write(&self, path: &Path) -> Result<(), CheckpointError> {
        let io = |error| CheckpointError::Io {
            path: path.to_path_buf(),
            error,
        };
        tender_world::files::write_atomically(path, &self.to_bytes()).map_err(io)
    }

    pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
        let bytes = std::fs::read(path).map_err(|error| CheckpointError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        Self::from_bytes(&bytes, path)
    }

    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Checkpoint, CheckpointError> {
        let bad = |reason: String| CheckpointError::Format {
            path: path.to_path_buf(),
            reason,
        };
        if bytes.len() < 20 || &bytes[..8] != MAGIC {
            return Err(bad(
                "not a Tender checkpoint (magic bytes `TENDERCK` missing)".into(),
            ));
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if version != FORMAT_VERSION {
            return Err(bad(format!(
                "format version {version}, this build reads version {FORMAT_VERSION}"
            )));
        }
        let (body, crc_bytes) = bytes.split_at(bytes.len() - 4);
        let stored = u32::from_le_bytes(crc_bytes.try_into().expect("4 bytes"));
        let actual = crc32fast::hash(body);
        if stored != actual {
            return Err(bad(format!(
                "checksum mismatch (stored {stored:#010x}, computed {actual:#010x}): the file is corrupt or truncated"
            )));
        }
        let header_len = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes")) as usize;
        let header_end = 16usize
            .checked_add(header_len)
            .filter(|&e| e <= body.len())
            .ok_or_else(|| {
                bad(format!(
                    "header length {header_len} runs past the end of the file"
                ))
            })?;
        let header: CheckpointHeader = serde_json::from_slice(&body[16..header_end])
            .map_err(|e| bad(format!("header is not valid: {e}")))?;
        if header.format_version != FORMAT_VERSION {
            return Err(bad(format!(
                "header field `format_version` is {}, expected {FORMAT_VERSION}",
                header.format_version
            )));
        }
        let mut tensors = BTreeMap::new();
        let mut at = header_end;
        for info in &header.tensors {
            let len: usize = info.shape.iter().product();
            let end = at + len * 4;
            if end > body.len() {
                return Err(bad(format!(
                    "tensor `{}` (shape {:?}) runs past the end of the data",
                    info.name, info.shape
                )));
            }
            let values = body[at..end]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
                .collect();
            tensors.insert(info.name.clone(), (info.shape.clone(), values));
            at = end;
        }
        if at != body.len() {
            return Err(bad(format!(
                "{} bytes after the last tensor",
                body.len() - at
            )));
        }
        Ok(Checkpoint {
            header,
            tensors,
            path: path.to_path_buf(),
        })
    }

    /// Copies every parameter of `module` (named under `prefix`) from the checkpoint, checking shapes.
    pub fn load_module(
        &self,
        module: &mut dyn Module,
        prefix: &str,
    ) -> Result<(), CheckpointError> {
        let mut error = None;
        module.visit(prefix, &mut |name, p: &mut Param| {
            if error.is_some() {
                return;
            }
            match self.tensors.get(name) {
                None => {
                    let hint = if name.starts_with("critic") || name.starts_with("curiosity") {
                        "; a policy-only file cannot continue training".to_string()
                    } else {
                        String::new()
                    };
                    error = Some(CheckpointError::Missing {
                        path: self.path.clone(),
                        tensor: name.to_string(),
                        available: self.tensors.len(),
                        hint,
                    })
                }
                Some((shape, _)) if *shape != p.shape => {
                    error = Some(CheckpointError::Shape {
                        path: self.path.clone(),
                        tensor: name.to_string(),
                        expected: p.shape.clone(),
                        found: shape.clone(),
                    })
                }
                Some((_, values)) => p.value.copy_from_slice(values),
            }
        });
        error.map_or(Ok(()), Err)
    }

    fn load_adam(
        &self,
        adam: &mut Adam,
        module: &mut dyn Module,
        prefix: &str,
        label: &str,
    ) -> Result<(), CheckpointError> {
        adam.first.clear();
        adam.second.clear();
        for (name, shape) in names_of(module, prefix) {
            for (which, target) in [("first", &mut adam.first), ("second", &mut adam.second)] {
                let key = format!("optimizer.{label}.{which}.{name}");
                match self.tensors.get(&key) {
                    Some((s, v)) if *s == shape => target.push(v.clone()),
                    Some((s, _)) => {
                        return Err(CheckpointError::Shape {
                            path: self.path.clone(),
                            tensor: key,
                            expected: shape,
                            found: s.clone(),
                        });
                    }
                    None => {
                        return Err(CheckpointError::Missing {
                            path: self.path.clone(),
                            tensor: key,
                            available: self.tensors.len(),
                            hint: String::new(),
                        });
                    }
                }
            }
        }
        Ok(())
    }

    /// Gives a checkpoint trained on the paper's worker communication image the middle-scale channel
    /// (`Hyperparameters::middle_scale`): every first-layer weight that reads the worker's communication
    /// image (the worker's actor, the critic's worker encoder, the worker's curiosity, and their
    /// optimizer moments) gets zero weights for the new last channel, so the widened networks compute what
    /// the old ones did until trained. Returns how many tensors were widened.
    pub fn add_middle_scale_channel(&mut self) -> Result<usize, CheckpointError> {
        use tender_world::observe::channel::worker_communication;
        const READERS: [&str; 3] = [
            "actor.worker.encoder.communication.conv1.weight",
            "critic.encoder.worker.communication.conv1.weight",
            "curiosity.worker.encoder.communication.conv1.weight",
        ];
        if self
            .header
            .hyperparameters
            .as_ref()
            .is_some_and(|h| h.middle_scale)
        {
            return Err(format_error(
                &self.path,
                "it was trained with middle_scale = true: it has the middle-scale channel already"
                    .into(),
            ));
        }
        let old_channels = worker_communication::COUNT;
        let readers: Vec<String> = self
            .tensors
            .keys()
            .filter(|name| READERS.iter().any(|reader| name.ends_with(reader)))
            .cloned()
            .collect();
        // Check every reader before changing any, so that a refused file is left as it was.
        for name in &readers {
            let shape = &self.tensors[name].0;
            if shape.len() != 2 || !shape[0].is_multiple_of(old_channels) {
                return Err(format_error(
                    &self.path,
                    format!(
                        "tensor `{name}` has shape {shape:?}, not [{old_channels} channels x kernel, outputs]: is it already widened?"
                    ),
                ));
            }
        }
        for name in &readers {
            let (shape, values) = self.tensors.get_mut(name).expect("listed above");
            // Rows are `[channel][ky][kx]`: the new channel's rows come last.
            let (patch, outputs) = (shape[0], shape[1]);
            let kernel_area = patch / old_channels;
            values.resize((patch + kernel_area) * outputs, 0.0);
            shape[0] = patch + kernel_area;
        }
        for info in &mut self.header.tensors {
            info.shape.clone_from(&self.tensors[&info.name].0);
        }
        if let Some(hyper) = &mut self.header.hyperparameters {
            hyper.middle_scale = true;
        }
        Ok(readers.len())
    }

    /// Loads the actors, and, if the file has them, the critic, curiosity and optimizer state.
    /// Returns whether the training state (critic onwards) was present.
    pub fn load_networks(&self, nets: &mut Networks) -> Result<bool, CheckpointError> {
        self.load_module(&mut nets.actors[0], "actor.worker")?;
        self.load_module(&mut nets.actors[1], "actor.station")?;
        if !self.tensors.keys().any(|k| k.starts_with("critic.")) {
            return Ok(false);
        }
        self.load_module(&mut nets.critic, "critic")?;
        self.load_module(&mut nets.curiosity[0], "curiosity.worker")?;
        self.load_module(&mut nets.curiosity[1], "curiosity.station")?;
        nets.critic.max_agents = self.header.critic_max_agents.max(1.0);
        nets.curiosity_updates = self.header.curiosity_updates;
        if let Some(steps) = self.header.optimizer_steps {
            let mut policy = Adam {
                step: steps[0],
                ..Default::default()
            };
            // The policy optimizer's parameters in its visiting order: actors, then the critic.
            let mut tmp_first = Vec::new();
            let mut tmp_second = Vec::new();
            let [worker, station] = &mut nets.actors;
            let modules: [(&mut dyn Module, &str); 3] = [
                (worker, "actor.worker"),
                (station, "actor.station"),
                (&mut nets.critic, "critic"),
            ];
            for (module, prefix) in modules {
                let mut part = Adam::default();
                self.load_adam(&mut part, module, prefix, "policy")?;
                tmp_first.extend(part.first);
                tmp_second.extend(part.second);
            }
            policy.first = tmp_first;
            policy.second = tmp_second;
            nets.optimizer = policy;
            for (r, (prefix, label)) in [
                ("curiosity.worker", "curiosity_worker"),
                ("curiosity.station", "curiosity_station"),
            ]
            .into_iter()
            .enumerate()
            {
                let mut adam = Adam {
                    step: steps[1 + r],
                    ..Default::default()
                };
                self.load_adam(&mut adam, &mut nets.curiosity[r], prefix, label)?;
                nets.curiosity_optimizers[r] = adam;
            }
        }
        Ok(true)
    }
}
