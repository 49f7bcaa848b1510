//! Studies in the queue (migrations/0004_studies.sql): a study and its child jobs are stored in
//! one transaction, so a refused or failed request leaves nothing behind; the children are
//! ordinary queued jobs that any worker claims; cancelling a study cancels every unfinished
//! child at once (queued ones) or asks their workers to stop (running ones).

use serde_json::Value;

use super::{
    JobRecord, JobState, Pool, Queue, QueueError, QueueRow, Result, begin_write, job_from_row,
    on_pool, sql,
};
use crate::spec::JobSpec;

/// A study to store: its checked plan and how to enqueue it.
#[derive(Debug, Clone)]
pub struct NewStudy {
    /// A label for people.
    pub name: Option<String>,
    /// The varied field (dotted path).
    pub field: String,
    /// The normalised base spec.
    pub base: JobSpec,
    /// (value, child spec) in order.
    pub children: Vec<(Value, JobSpec)>,
    /// A repeated request with the same key returns the first study.
    pub idempotency_key: Option<String>,
}

/// What storing a study did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StudyCreated {
    /// The study id.
    pub id: i64,
    /// False when an earlier study with the same idempotency key was returned.
    pub created: bool,
}

/// One child of a study.
#[derive(Debug, Clone)]
pub struct StudyChild {
    /// 0-based position (the order of the values).
    pub position: u32,
    /// The varied field's value for this child.
    pub value: Value,
    /// The child job.
    pub job: JobRecord,
}

/// A study as the read side sees it.
#[derive(Debug, Clone)]
pub struct StudyRecord {
    /// The study id.
    pub id: i64,
    /// Its label.
    pub name: Option<String>,
    /// The varied field.
    pub field: String,
    /// The normalised base spec (JSON).
    pub spec: Value,
    /// A cancel was asked for.
    pub cancel_requested: bool,
    /// RFC 3339 UTC.
    pub created_at: String,
    /// The children, in order.
    pub children: Vec<StudyChild>,
}

impl StudyRecord {
    /// The study's state from its children's: `queued` while none has started, `running`
    /// while any is unfinished, then `succeeded` when all succeeded, `cancelled` when any was
    /// cancelled (and none failed), else `failed`.
    pub fn state(&self) -> JobState {
        let states: Vec<JobState> = self.children.iter().map(|c| c.job.state).collect();
        if states.iter().all(|s| *s == JobState::Queued) {
            JobState::Queued
        } else if states.iter().any(|s| !s.is_terminal()) {
            JobState::Running
        } else if states.iter().all(|s| *s == JobState::Succeeded) {
            JobState::Succeeded
        } else if states.contains(&JobState::Failed) {
            JobState::Failed
        } else {
            JobState::Cancelled
        }
    }

    /// How many children are in each state, every state listed.
    pub fn counts(&self) -> Vec<(JobState, usize)> {
        [
            JobState::Queued,
            JobState::Running,
            JobState::Succeeded,
            JobState::Failed,
            JobState::Cancelled,
        ]
        .into_iter()
        .map(|s| (s, self.children.iter().filter(|c| c.job.state == s).count()))
        .collect()
    }
}

/// What cancelling a study did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StudyCancelled {
    /// Queued children cancelled at once.
    pub cancelled: u64,
    /// Running children asked to stop after their current step.
    pub stopping: u64,
}

fn study_from_row(r: &impl QueueRow) -> Result<StudyRecord> {
    let id = r.int("id")?;
    let spec = r.text("spec")?;
    Ok(StudyRecord {
        id,
        name: r.opt_text("name")?,
        field: r.text("field")?,
        spec: serde_json::from_str(&spec).map_err(|e| QueueError::Corrupt {
            job_id: id,
            reason: format!("study spec: {e}"),
        })?,
        cancel_requested: r.int("cancel_requested")? != 0,
        created_at: r.time("created_at_s")?,
        children: Vec::new(),
    })
}

macro_rules! study_columns {
    () => {
        "id, name, field, spec, cancel_requested, \
         created_at AS created_at_s"
    };
}

impl Queue {
    /// Stores a study and enqueues its children, all in one transaction (nothing is stored if
    /// any part fails). With an idempotency key already used for the same request, returns
    /// that study (`created: false`); for a different one, an error.
    pub async fn create_study(&self, study: NewStudy) -> Result<StudyCreated> {
        if let Some(key) = &study.idempotency_key
            && (key.is_empty() || key.len() > 255)
        {
            return Err(QueueError::Invalid {
                field: "idempotency_key",
                reason: "must be 1 to 255 characters".into(),
            });
        }
        let to_json = |spec: &JobSpec| {
            serde_json::to_string(spec).map_err(|e| QueueError::Invalid {
                field: "spec",
                reason: e.to_string(),
            })
        };
        let base_json = to_json(&study.base.clone().normalised()?)?;
        let mut children = Vec::with_capacity(study.children.len());
        for (value, spec) in &study.children {
            let spec = spec.clone().normalised()?;
            children.push((value.to_string(), to_json(&spec)?, spec.spec_version));
        }
        let max_attempts = i64::from(self.opts.max_attempts);
        let (id, created) = on_pool!(self, pool, pg => {
            let mut tx = begin_write!(pool, pg);
            if let Some(key) = &study.idempotency_key {
                if pg {
                    // Two requests with one key: the second waits here until the first
                    // commits, then finds its study (SQLite's BEGIN IMMEDIATE does the same).
                    sqlx::query("SELECT pg_advisory_xact_lock(hashtextextended($1, 4))")
                        .bind(key)
                        .execute(&mut *tx)
                        .await?;
                }
                let existing: Option<(i64, String, String)> =
                    sqlx::query_as("SELECT id, field, spec FROM studies WHERE idempotency_key = $1")
                        .bind(key)
                        .fetch_optional(&mut *tx)
                        .await?;
                if let Some((id, field, spec)) = existing {
                    let values: Vec<String> = sqlx::query_scalar(
                        "SELECT value FROM study_jobs WHERE study_id = $1 ORDER BY position",
                    )
                    .bind(id)
                    .fetch_all(&mut *tx)
                    .await?;
                    let same_values = values
                        == children
                            .iter()
                            .map(|(v, _, _)| v.clone())
                            .collect::<Vec<_>>();
                    let same_spec = serde_json::from_str::<Value>(&spec).ok()
                        == serde_json::from_str::<Value>(&base_json).ok();
                    if field != study.field || !same_values || !same_spec {
                        return Err(QueueError::StudyIdempotencyConflict {
                            key: key.clone(),
                            existing_id: id,
                        });
                    }
                    return Ok(StudyCreated { id, created: false });
                }
            }
            let id: i64 = sqlx::query_scalar(
                "INSERT INTO studies (name, field, spec, idempotency_key) VALUES ($1, $2, $3, $4) \
                 RETURNING id",
            )
            .bind(&study.name)
            .bind(&study.field)
            .bind(&base_json)
            .bind(&study.idempotency_key)
            .fetch_one(&mut *tx)
            .await?;
            for (position, (value, spec_json, version)) in children.iter().enumerate() {
                let job_id: i64 = sqlx::query_scalar(
                    "INSERT INTO jobs (spec, spec_version, priority, max_attempts) \
                     VALUES ($1, $2, 0, $3) RETURNING id",
                )
                .bind(spec_json)
                .bind(i64::from(*version))
                .bind(max_attempts)
                .fetch_one(&mut *tx)
                .await?;
                sqlx::query(
                    "INSERT INTO study_jobs (study_id, position, value, job_id) VALUES ($1, $2, $3, $4)",
                )
                .bind(id)
                .bind(position as i64)
                .bind(value)
                .bind(job_id)
                .execute(&mut *tx)
                .await?;
            }
            tx.commit().await?;
            (id, true)
        });
        Ok(StudyCreated { id, created })
    }

    /// One study with its children, or `None`.
    pub async fn study(&self, id: i64) -> Result<Option<StudyRecord>> {
        let study = on_pool!(self, pool, _pg => {
            let row = sqlx::query(concat!(
                "SELECT ",
                study_columns!(),
                " FROM studies WHERE id = $1"
            ))
            .bind(id)
            .fetch_optional(pool)
            .await?;
            row.map(|r| study_from_row(&r)).transpose()?
        });
        let Some(mut study) = study else {
            return Ok(None);
        };
        study.children = self.study_children(id).await?;
        Ok(Some(study))
    }

    /// A page of studies with their children, newest first; pass the last id of a page as
    /// `before_id` for the next. `limit` is clamped to 1..=100.
    pub async fn studies(&self, before_id: Option<i64>, limit: u32) -> Result<Vec<StudyRecord>> {
        let studies: Vec<StudyRecord> = on_pool!(self, pool, _pg => {
            let rows = sqlx::query(concat!(
                "SELECT ",
                study_columns!(),
                " FROM studies WHERE ($1 IS NULL OR id < $1) ORDER BY id DESC LIMIT $2"
            ))
            .bind(before_id)
            .bind(i64::from(limit.clamp(1, 100)))
            .fetch_all(pool)
            .await?;
            rows.iter().map(study_from_row).collect::<Result<_>>()?
        });
        let mut out = Vec::with_capacity(studies.len());
        for mut study in studies {
            study.children = self.study_children(study.id).await?;
            out.push(study);
        }
        Ok(out)
    }

    async fn study_children(&self, study_id: i64) -> Result<Vec<StudyChild>> {
        on_pool!(self, pool, _pg => {
            let rows = sqlx::query(concat!(
                "SELECT study_jobs.position AS study_position, study_jobs.value AS study_value, ",
                job_columns!(),
                " FROM study_jobs JOIN jobs ON jobs.id = study_jobs.job_id \
                 WHERE study_jobs.study_id = $1 ORDER BY study_jobs.position"
            ))
            .bind(study_id)
            .fetch_all(pool)
            .await?;
            rows.iter().map(child_from_row).collect()
        })
    }

    /// Cancels a study: its queued children become cancelled at once, its running ones are
    /// asked to stop after their current step (as [`Queue::cancel`] does for one job).
    /// `StudyNotFound` for an unknown id, `StudyFinished` when no child is left unfinished.
    pub async fn cancel_study(&self, id: i64) -> Result<StudyCancelled> {
        on_pool!(self, pool, pg => {
            let mut tx = begin_write!(pool, pg);
            // Locked on PostgreSQL, so that two cancels of one study count each child once.
            let exists: Option<i64> = sqlx::query_scalar(sql!(
                pg,
                "SELECT id FROM studies WHERE id = $1",
                "SELECT id FROM studies WHERE id = $1 FOR UPDATE"
            ))
            .bind(id)
            .fetch_optional(&mut *tx)
            .await?;
            if exists.is_none() {
                return Err(QueueError::StudyNotFound(id));
            }
            let cancelled = sqlx::query(
                "UPDATE jobs SET state = 'cancelled', cancel_requested = 1, \
                     error = 'cancelled with its study', finished_at = unixepoch('subsec') \
                 WHERE state = 'queued' AND id IN (SELECT job_id FROM study_jobs WHERE study_id = $1)",
            )
            .bind(id)
            .execute(&mut *tx)
            .await?
            .rows_affected();
            let stopping = sqlx::query(
                "UPDATE jobs SET cancel_requested = 1 \
                 WHERE state = 'running' AND id IN (SELECT job_id FROM study_jobs WHERE study_id = $1)",
            )
            .bind(id)
            .execute(&mut *tx)
            .await?
            .rows_affected();
            if cancelled + stopping == 0 {
                return Err(QueueError::StudyFinished(id));
            }
            sqlx::query("UPDATE studies SET cancel_requested = 1 WHERE id = $1")
                .bind(id)
                .execute(&mut *tx)
                .await?;
            tx.commit().await?;
            Ok(StudyCancelled {
                cancelled,
                stopping,
            })
        })
    }
}

fn child_from_row(r: &impl QueueRow) -> Result<StudyChild> {
    let job = job_from_row(r)?;
    let value = r.text("study_value")?;
    Ok(StudyChild {
        position: r.int("study_position")? as u32,
        value: serde_json::from_str(&value).map_err(|e| QueueError::Corrupt {
            job_id: job.id,
            reason: format!("study value: {e}"),
        })?,
        job,
    })
}
