//! Pretrained policy weights on disk and in the binary: a directory with `manifest.json`
//! (what the weights fit: observation layout, degrees of freedom, network, residual settings,
//! fluid, nozzle and heights; how they were trained; the SHA-256 of the weights file) and
//! `weights.json` (every network tensor as f32 values, and the observation normalisation).
//!
//! Loading checks, in this order, and refuses with a message that says what to do: the format
//! and its version, the observation layout against this build's
//! ([`printing::residual::CONTACT_OBSERVATION_LAYOUT`]), the checksum of the weights file, and
//! every tensor's name and shape against the network the manifest describes.
//! [`Pretrained::fits`] then says whether a job's configuration can use them, and why not.
//!
//! The writers shipped with ropetrick (`models/generalist/` for 2–5 cm on follow-tangent,
//! `models/generalist-high/` for 6.5–10 cm on the base turning half the lag, both trained by
//! `ropetrick pretrain`) are compiled into the binary ([`Writers::shipped`]) and go through the
//! same checks; a job starts from the one for its height ([`Writers::for_height`]).

use crate::net::{NetShape, NetworkKind, PolicyNet};
use crate::norm::Normaliser;
use crate::trainer::{ActionKind, BaseKind, TrainConfig};
use crate::{TrainError, VracerConfig};
use printing::residual::{CONTACT_OBSERVATION_LAYOUT, ResidualConfig};
use printing::{Dof, Observation};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::Path;
use tch::Tensor;
use viscous_thread::SimParams;

/// The `format` of a manifest.
pub const FORMAT: &str = "ropetrick-pretrained-policy";
/// The manifest format version this build reads and writes.
pub const FORMAT_VERSION: u32 = 1;
/// The manifest's file name.
pub const MANIFEST_FILE: &str = "manifest.json";
/// The weights' file name.
pub const WEIGHTS_FILE: &str = "weights.json";

/// How the weights were made (reproduce them with `command`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingRecord {
    /// The command that trained them.
    pub command: String,
    /// Seed of the curve distribution and the learner.
    pub seed: u64,
    /// Episodes trained.
    pub episodes: usize,
    /// Episode the kept policy was validated after (`None`: the untrained one).
    pub best_episode: Option<usize>,
    /// Mean policy / follow-tangent composite score on the validation curves (1 = the base).
    pub validation_ratio: f64,
    /// Heights trained at, m.
    pub heights_m: Vec<f64>,
    /// Training curves at each height.
    pub curves_per_height: usize,
    /// Validation curves at each height.
    pub validation_per_height: usize,
    /// The curve families drawn (empty in manifests written before families could be chosen:
    /// the command line then names them).
    #[serde(default)]
    pub families: Vec<printing::curves::CurveFamily>,
    /// Wall time, s, and the machine it ran on.
    pub wall_s: f64,
    /// The machine, in words.
    pub machine: String,
    /// The source revision (`git describe`), or "unknown".
    pub commit: String,
    /// When, UTC (RFC 3339).
    pub date: String,
    /// SHA-256 of the weights the run started from (`ropetrick pretrain --init DIR`); absent
    /// for a run from an untrained network.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_weights_sha256: Option<String>,
}

/// What the weights fit and how they were trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`FORMAT`].
    pub format: String,
    /// The manifest format's version ([`FORMAT_VERSION`]).
    pub format_version: u32,
    /// The contact observation's layout version the network reads.
    pub observation_layout: u32,
    /// The nozzle's degrees of freedom.
    pub dof: Vec<Dof>,
    /// The network.
    pub network: NetShape,
    /// The residual's base (always `follow-tangent`).
    pub base: BaseKind,
    /// The residual task's settings (decision period, bounds, look-ahead).
    pub residual: ResidualConfig,
    /// The fluid and thread the weights learned.
    pub sim: SimParams,
    /// The nozzle's speed bound, m/s.
    pub max_speed_m_s: f64,
    /// The control period, s.
    pub control_period_s: f64,
    /// The heights jobs may use the weights at, m: `ropetrick pretrain` writes the trained
    /// range; the shipped manifest narrows it to where the held-out bench found the writer
    /// better than follow-tangent (BENCHMARKS.md "The pretrained writer").
    pub height_range_m: [f64; 2],
    /// SHA-256 of the weights file, lowercase hex.
    pub weights_sha256: String,
    /// How they were trained.
    pub training: TrainingRecord,
    /// The weights' licence (SPDX).
    pub license: String,
    /// How a job fine-tunes them. `ropetrick pretrain` writes the default; like
    /// `height_range_m`, a shipped manifest sets it from the held-out bench. Absent in
    /// manifests written before it existed (the default).
    #[serde(default)]
    pub fine_tune: FineTuneRecipe,
}

/// How a job that starts its policy from the weights fine-tunes them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FineTuneRecipe {
    /// Hold the writer still (its layers and its input normalisation) while the job's critic
    /// burns in ([`crate::TrainConfig::fine_tune_critic_first`], which overrides it). Off in
    /// both shipped manifests. With the 2–5 cm writer at 2 cm about 14 of 19 fine-tunes beat
    /// scratch with it, 17 of 20 without. With the 6.5–10 cm writer shipped before the present
    /// one (seed 0 of its command), at 8 cm 15 of 20 did against 14, but at a higher mean
    /// composite (6.70 mm against 6.62), and at 10 cm its
    /// fine-tunes' mean rose from 23.14 to 23.76 mm (BENCHMARKS.md "The fine-tune recipe per
    /// writer").
    #[serde(default)]
    pub critic_first: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct NamedTensor {
    name: String,
    shape: Vec<i64>,
    values: Vec<f32>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WeightsFile {
    tensors: Vec<NamedTensor>,
    normaliser: Normaliser,
}

/// Loaded and checked pretrained weights.
#[derive(Debug, Clone, PartialEq)]
pub struct Pretrained {
    manifest: Manifest,
    weights: WeightsFile,
    source: String,
}

fn refuse(source: &str, reason: impl Into<String>) -> TrainError {
    TrainError::Pretrained {
        location: source.to_string(),
        reason: reason.into(),
    }
}

/// SHA-256 of `bytes`, lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

const SHIPPED_MANIFEST: &[u8] = include_bytes!("../../../models/generalist/manifest.json");
const SHIPPED_WEIGHTS: &[u8] = include_bytes!("../../../models/generalist/weights.json");
const SHIPPED_HIGH_MANIFEST: &[u8] =
    include_bytes!("../../../models/generalist-high/manifest.json");
const SHIPPED_HIGH_WEIGHTS: &[u8] = include_bytes!("../../../models/generalist-high/weights.json");

impl Pretrained {
    /// The 2–5 cm writer shipped with ropetrick (`models/generalist/`, compiled in), checked.
    pub fn shipped() -> Result<Self, TrainError> {
        Self::from_bytes(
            SHIPPED_MANIFEST,
            SHIPPED_WEIGHTS,
            "the shipped weights (models/generalist)",
        )
    }

    /// The 6.5–10 cm writer shipped with ropetrick (`models/generalist-high/`, compiled in),
    /// checked.
    pub fn shipped_high() -> Result<Self, TrainError> {
        Self::from_bytes(
            SHIPPED_HIGH_MANIFEST,
            SHIPPED_HIGH_WEIGHTS,
            "the shipped weights (models/generalist-high)",
        )
    }

    /// Read and check `dir/manifest.json` and `dir/weights.json`.
    pub fn load_dir(dir: &Path) -> Result<Self, TrainError> {
        let source = dir.display().to_string();
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read(&path)
                .map_err(|e| refuse(&source, format!("cannot read {}: {e}", path.display())))
        };
        Self::from_bytes(&read(MANIFEST_FILE)?, &read(WEIGHTS_FILE)?, &source)
    }

    /// Check a manifest and its weights file given as bytes; `source` names them in errors.
    pub fn from_bytes(manifest: &[u8], weights: &[u8], source: &str) -> Result<Self, TrainError> {
        let value: serde_json::Value = serde_json::from_slice(manifest)
            .map_err(|e| refuse(source, format!("{MANIFEST_FILE} is not JSON: {e}")))?;
        if value.get("format").and_then(|f| f.as_str()) != Some(FORMAT) {
            return Err(refuse(
                source,
                format!(
                    "{MANIFEST_FILE} is not a ropetrick pretrained-policy manifest (`format` is not \"{FORMAT}\")"
                ),
            ));
        }
        let version = value.get("format_version").and_then(|v| v.as_u64());
        if version != Some(u64::from(FORMAT_VERSION)) {
            return Err(refuse(
                source,
                format!(
                    "manifest format version {} but this build reads {FORMAT_VERSION}: use a matching ropetrick or retrain with `ropetrick pretrain`",
                    version.map_or("missing".into(), |v| v.to_string())
                ),
            ));
        }
        let manifest: Manifest = serde_json::from_value(value)
            .map_err(|e| refuse(source, format!("{MANIFEST_FILE}: {e}")))?;
        if manifest.observation_layout != CONTACT_OBSERVATION_LAYOUT {
            return Err(refuse(
                source,
                format!(
                    "the weights read observation layout {} but this build observes layout {CONTACT_OBSERVATION_LAYOUT}: retrain them with `ropetrick pretrain`",
                    manifest.observation_layout
                ),
            ));
        }
        // a job acts through these settings (the dead band among them): refuse them here, not
        // in every job that would start from the weights
        if let Err(e) = manifest.residual.validate() {
            return Err(refuse(source, format!("{MANIFEST_FILE}: {e}")));
        }
        let actual = sha256_hex(weights);
        if actual != manifest.weights_sha256 {
            return Err(refuse(
                source,
                format!(
                    "checksum mismatch: {WEIGHTS_FILE} has SHA-256 {actual}, the manifest says {} (the file is damaged or not the one trained; restore it or retrain with `ropetrick pretrain`)",
                    manifest.weights_sha256
                ),
            ));
        }
        let weights: WeightsFile = serde_json::from_slice(weights)
            .map_err(|e| refuse(source, format!("{WEIGHTS_FILE}: {e}")))?;
        let this = Pretrained {
            manifest,
            weights,
            source: source.to_string(),
        };
        this.check_tensors()?;
        Ok(this)
    }

    fn check_tensors(&self) -> Result<(), TrainError> {
        let reference = PolicyNet::new(self.manifest.network.clone(), 0.5, 1.0, 0);
        if reference.names().len() != self.weights.tensors.len() {
            return Err(refuse(
                &self.source,
                format!(
                    "{} tensors for a network of {}",
                    self.weights.tensors.len(),
                    reference.names().len()
                ),
            ));
        }
        for ((name, p), t) in reference
            .names()
            .iter()
            .zip(reference.params())
            .zip(&self.weights.tensors)
        {
            let shape = p.size();
            let count: i64 = t.shape.iter().product();
            if &t.name != name || t.shape != shape || count != t.values.len() as i64 {
                return Err(refuse(
                    &self.source,
                    format!(
                        "tensor `{}` {:?} does not match the manifest's network (`{name}` {shape:?})",
                        t.name, t.shape
                    ),
                ));
            }
            if t.values.iter().any(|v| !v.is_finite()) {
                return Err(refuse(
                    &self.source,
                    format!("tensor `{name}` is not finite"),
                ));
            }
        }
        let dim = self.manifest.network.obs_dim;
        let norm = &self.weights.normaliser;
        if norm.mean.len() != dim || norm.std.len() != dim {
            return Err(refuse(
                &self.source,
                format!(
                    "the normalisation has {} inputs, the network {dim}",
                    norm.mean.len()
                ),
            ));
        }
        Ok(())
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// Where they were read from, in words.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// The observation normalisation the network was trained with.
    pub fn normaliser(&self) -> &Normaliser {
        &self.weights.normaliser
    }

    /// Whether a run of `cfg` can start from these weights; the reason when not.
    pub fn fits(&self, cfg: &TrainConfig) -> Result<(), String> {
        let m = &self.manifest;
        if cfg.action != ActionKind::Residual {
            return Err(
                "the pretrained writer is a residual policy; this job uses the absolute action"
                    .into(),
            );
        }
        if cfg.env.observation != Observation::Contact {
            return Err("the pretrained writer reads the contact observation".into());
        }
        if cfg.env.dof != m.dof {
            return Err(format!(
                "the pretrained writer moves {:?}; this job's degrees of freedom are {:?}",
                m.dof, cfg.env.dof
            ));
        }
        if cfg.network != NetworkKind::Mlp
            || cfg.learner.hidden_sizes != m.network.hidden_sizes
            || cfg.learner.activation != m.network.activation
        {
            return Err(format!(
                "the pretrained writer is an MLP {:?}; this job's network differs",
                m.network.hidden_sizes
            ));
        }
        if !cfg.residual.acts_like(&m.residual) {
            return Err("the residual settings (decision period, bounds, look-ahead) differ from the pretrained writer's".into());
        }
        if cfg.env.sim != m.sim {
            return Err(
                "the fluid or thread differs from the one the pretrained writer learned".into(),
            );
        }
        if cfg.env.max_speed_m_s != m.max_speed_m_s
            || cfg.env.control_period_s != m.control_period_s
        {
            return Err(format!(
                "the pretrained writer learned a {} m/s speed bound at a {} s control period",
                m.max_speed_m_s, m.control_period_s
            ));
        }
        let [lo, hi] = m.height_range_m;
        if !(lo..=hi).contains(&cfg.env.height_m) {
            return Err(format!(
                "the pretrained writer is used at heights {:.1}–{:.1} cm; this job prints at {:.1} cm",
                lo * 100.0,
                hi * 100.0,
                cfg.env.height_m * 100.0
            ));
        }
        Ok(())
    }

    /// The network's tensors, in order.
    pub fn tensors(&self) -> Vec<Tensor> {
        self.weights
            .tensors
            .iter()
            .map(|t| Tensor::from_slice(&t.values).reshape(t.shape.as_slice()))
            .collect()
    }

    /// Load the weights and their normalisation into `learner` (same network shape).
    pub fn load_into(&self, learner: &mut crate::Vracer) -> Result<(), TrainError> {
        if learner.net().shape() != &self.manifest.network {
            return Err(refuse(
                &self.source,
                "the learner's network is not the manifest's",
            ));
        }
        learner.net_mut().load(&self.tensors())?;
        learner.set_normaliser(self.weights.normaliser.clone());
        Ok(())
    }

    /// A learner acting with these weights (`cfg`'s hidden sizes must be the manifest's).
    pub fn learner(
        &self,
        cfg: VracerConfig,
        bounds: &[(f64, f64)],
        seed: u64,
    ) -> Result<crate::Vracer, TrainError> {
        let mut learner = crate::Vracer::new(
            cfg,
            self.manifest.network.kind,
            self.manifest.network.obs_dim,
            bounds,
            seed,
        )?;
        self.load_into(&mut learner)?;
        Ok(learner)
    }

    /// Write `dir/weights.json` and `dir/manifest.json` (its checksum filled in here).
    pub fn write_dir(
        dir: &Path,
        mut manifest: Manifest,
        named: &[(String, Tensor)],
        normaliser: &Normaliser,
    ) -> Result<Self, TrainError> {
        std::fs::create_dir_all(dir).map_err(|e| TrainError::checkpoint(dir, e))?;
        let tensors = named
            .iter()
            .map(|(name, t)| {
                let t = t.detach().to_kind(tch::Kind::Float).contiguous();
                let values = Vec::<f32>::try_from(t.flatten(0, -1))?;
                Ok(NamedTensor {
                    name: name.clone(),
                    shape: t.size(),
                    values,
                })
            })
            .collect::<Result<Vec<_>, tch::TchError>>()?;
        let weights = WeightsFile {
            tensors,
            normaliser: normaliser.clone(),
        };
        let bytes = serde_json::to_vec(&weights).map_err(|e| TrainError::checkpoint(dir, e))?;
        manifest.weights_sha256 = sha256_hex(&bytes);
        let path = dir.join(WEIGHTS_FILE);
        std::fs::write(&path, &bytes).map_err(|e| TrainError::checkpoint(&path, e))?;
        let mut json =
            serde_json::to_vec_pretty(&manifest).map_err(|e| TrainError::checkpoint(dir, e))?;
        json.push(b'\n');
        let path = dir.join(MANIFEST_FILE);
        std::fs::write(&path, &json).map_err(|e| TrainError::checkpoint(&path, e))?;
        Self::load_dir(dir)
    }
}

/// The writers a run may start from, each trained for its manifest's `height_range_m`. One
/// network did not learn across 2–10 cm (BENCHMARKS.md "The shipped writer is now the 2–5 cm
/// one"), and above 5 cm a writer learns only on a base that turns part of the lag, so the
/// heights are split between writers.
#[derive(Debug, Clone, PartialEq)]
pub struct Writers {
    writers: Vec<Pretrained>,
}

impl Writers {
    /// The writers shipped with ropetrick: 2–5 cm (`models/generalist/`) and 6.5–10 cm
    /// (`models/generalist-high/`), checked.
    pub fn shipped() -> Result<Self, TrainError> {
        Ok(Writers {
            writers: vec![Pretrained::shipped()?, Pretrained::shipped_high()?],
        })
    }

    /// Only `writer` (e.g. `--pretrained DIR`), at every height.
    pub fn one(writer: Pretrained) -> Self {
        Writers {
            writers: vec![writer],
        }
    }

    /// The writers, in order.
    pub fn all(&self) -> &[Pretrained] {
        &self.writers
    }

    /// The writer for a run at `height_m`: the first whose height range holds it, else the one
    /// whose range is nearest (the earlier of two as near). Outside every range a run still
    /// gets that writer's zero-shot print and its policy trains from scratch
    /// ([`Pretrained::fits`] says why).
    pub fn for_height(&self, height_m: f64) -> Option<&Pretrained> {
        let distance = |w: &Pretrained| {
            let [lo, hi] = w.manifest().height_range_m;
            (lo - height_m).max(height_m - hi).max(0.0)
        };
        self.writers
            .iter()
            .min_by(|a, b| distance(a).total_cmp(&distance(b)))
    }
}
