//! Where artifacts and checkpoints live (`--artifact-store`, `ROPETRICK_ARTIFACT_STORE`):
//! [`ArtifactStore`] over `object_store`, a local directory (`file://`, by default
//! `<data-dir>/artifacts`, today's layout) or an S3-compatible bucket (`s3://BUCKET/PREFIX`,
//! endpoint and credentials from the standard `AWS_*` variables).
//!
//! Keys are the artifact rows' paths (`artifacts/<job>/<attempt>/<file>`) with their leading
//! `artifacts/` replaced by the store's root, so they are attempt-scoped: a worker that lost its
//! lease writes under its own attempt, and the fenced row (not the upload) is what makes an
//! object part of a job. Uploads are create-only: an existing key is never overwritten.

use bytes::Bytes;
use futures_util::stream::BoxStream;
use futures_util::{StreamExt, TryStreamExt};
use object_store::path::Path as StorePath;
use object_store::{ObjectStore, ObjectStoreExt, PutMode, PutOptions, PutPayload};
use std::fmt;
use std::path::{Component, Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

/// The first segment of every artifact row's path, which the store's root replaces.
const ARTIFACTS_SEGMENT: &str = "artifacts";

/// What went wrong with the artifact store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// A bad `--artifact-store` value, or a key that is not an artifact path.
    #[error("{field}: {reason}")]
    Invalid {
        /// The field at fault.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// No object under that key.
    #[error("no artifact at {key}")]
    NotFound {
        /// The key looked up.
        key: String,
    },
    /// The store answered with an error (unreachable, refused, ...).
    #[error("artifact store: {0}")]
    Store(#[from] object_store::Error),
    /// Reading or writing a local file.
    #[error("{path}: {source}")]
    Io {
        /// The local path.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

type Result<T> = std::result::Result<T, StoreError>;

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// An `--artifact-store` value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StoreUrl {
    /// `file:///ABSOLUTE/DIR`: a directory (created if missing), e.g. a shared mount.
    File(PathBuf),
    /// `s3://BUCKET/PREFIX`: an S3-compatible bucket; `AWS_ENDPOINT_URL` names a server other
    /// than Amazon's, `AWS_ALLOW_HTTP=true` allows one without TLS.
    S3 {
        /// The bucket (it must exist).
        bucket: String,
        /// Key prefix inside it, without slashes at either end (may be empty).
        prefix: String,
    },
}

impl StoreUrl {
    /// The default: `file://<data_dir>/artifacts`, where a job's files have always been.
    pub fn default_for(data_dir: &Path) -> Self {
        Self::File(data_dir.join(ARTIFACTS_SEGMENT))
    }
}

impl fmt::Display for StoreUrl {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::File(dir) => write!(f, "file://{}", dir.display()),
            Self::S3 { bucket, prefix } if prefix.is_empty() => write!(f, "s3://{bucket}"),
            Self::S3 { bucket, prefix } => write!(f, "s3://{bucket}/{prefix}"),
        }
    }
}

impl FromStr for StoreUrl {
    type Err = StoreError;

    fn from_str(s: &str) -> Result<Self> {
        let invalid = |reason: String| StoreError::Invalid {
            field: "artifact_store",
            reason,
        };
        let s = s.trim();
        if let Some(path) = s.strip_prefix("file://") {
            let path = PathBuf::from(path);
            if !path.is_absolute() {
                return Err(invalid(format!(
                    "file:// needs an absolute directory, e.g. file:///var/lib/ropetrick/artifacts (got {s:?})"
                )));
            }
            return Ok(Self::File(path));
        }
        if let Some(rest) = s.strip_prefix("s3://") {
            let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
            // S3's bucket naming rules: 3-63 of lowercase letters, digits, '.' and '-'.
            let bucket_ok = (3..=63).contains(&bucket.len())
                && bucket
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '.' || c == '-');
            if !bucket_ok {
                return Err(invalid(format!(
                    "bucket {bucket:?} is not an S3 bucket name (3 to 63 lowercase letters, digits, '.' or '-')"
                )));
            }
            let prefix = prefix.trim_matches('/');
            if prefix.split('/').any(|p| p == "." || p == "..") {
                return Err(invalid(format!(
                    "prefix {prefix:?} may not hold '.' or '..' segments"
                )));
            }
            return Ok(Self::S3 {
                bucket: bucket.to_string(),
                prefix: prefix.to_string(),
            });
        }
        if s.is_empty() {
            return Err(invalid(
                "is empty; give file:///DIR or s3://BUCKET/PREFIX".into(),
            ));
        }
        match s.split_once("://") {
            Some((scheme, _)) => Err(invalid(format!(
                "unknown scheme {scheme:?}: use file:///DIR or s3://BUCKET/PREFIX"
            ))),
            None => Err(invalid(format!(
                "{s:?} is not a URL: use file:///DIR or s3://BUCKET/PREFIX"
            ))),
        }
    }
}

/// The artifact store; cheap to clone.
#[derive(Debug, Clone)]
pub struct ArtifactStore {
    inner: Arc<dyn ObjectStore>,
    url: StoreUrl,
    prefix: String,
}

impl ArtifactStore {
    /// Opens the store: creates a `file://` directory, or configures the S3 client from the
    /// environment (no request is made: [`ArtifactStore::check`] makes one).
    pub fn open(url: &StoreUrl) -> Result<Self> {
        Self::open_with(url, &[])
    }

    /// [`ArtifactStore::open`], with S3 settings named as their `AWS_*` variables
    /// (`AWS_ENDPOINT_URL`, `AWS_ACCESS_KEY_ID`, ...) taking precedence over the environment's.
    pub fn open_with(url: &StoreUrl, aws_settings: &[(String, String)]) -> Result<Self> {
        let (inner, prefix): (Arc<dyn ObjectStore>, String) = match url {
            StoreUrl::File(dir) => {
                std::fs::create_dir_all(dir).map_err(io_error(dir))?;
                let fs = object_store::local::LocalFileSystem::new_with_prefix(dir)?;
                (Arc::new(fs), String::new())
            }
            StoreUrl::S3 { bucket, prefix } => {
                let mut builder = object_store::aws::AmazonS3Builder::from_env();
                for (name, value) in aws_settings {
                    let key =
                        name.to_ascii_lowercase()
                            .parse()
                            .map_err(|e| StoreError::Invalid {
                                field: "artifact_store",
                                reason: format!("{name}: {e}"),
                            })?;
                    builder = builder.with_config(key, value);
                }
                // object_store's default retries a request for up to 3 minutes; a server or a
                // worker should say an unreachable store within seconds (the worker's own
                // retries keep a finished job's uploads going for longer).
                let retry = object_store::RetryConfig {
                    max_retries: 4,
                    retry_timeout: std::time::Duration::from_secs(15),
                    ..object_store::RetryConfig::default()
                };
                let s3 = builder
                    .with_retry(retry)
                    .with_bucket_name(bucket)
                    .build()
                    .map_err(|e| StoreError::Invalid {
                        field: "artifact_store",
                        reason: format!("{url}: {e}"),
                    })?;
                (Arc::new(s3), prefix.clone())
            }
        };
        Ok(Self {
            inner,
            url: url.clone(),
            prefix,
        })
    }

    /// The URL it was opened with.
    pub fn url(&self) -> &StoreUrl {
        &self.url
    }

    /// Whether this store *is* `<data_dir>/artifacts`, so that files a process writes there
    /// are already stored and are read in place.
    pub fn is_in_place(&self, data_dir: &Path) -> bool {
        match &self.url {
            StoreUrl::File(dir) => {
                let local = data_dir.join(ARTIFACTS_SEGMENT);
                match (dir.canonicalize(), local.canonicalize()) {
                    (Ok(a), Ok(b)) => a == b,
                    _ => *dir == local,
                }
            }
            StoreUrl::S3 { .. } => false,
        }
    }

    /// The object key of an artifact path (`artifacts/<job>/...`, relative to a data dir).
    fn key(&self, artifact_path: &Path) -> Result<StorePath> {
        let mut parts = Vec::new();
        let mut components = artifact_path.components();
        match components.next() {
            Some(Component::Normal(first)) if first == ARTIFACTS_SEGMENT => {}
            _ => {
                return Err(StoreError::Invalid {
                    field: "path",
                    reason: format!(
                        "{} is not an artifact path (artifacts/<job>/<attempt>/...)",
                        artifact_path.display()
                    ),
                });
            }
        }
        for component in components {
            match component {
                Component::Normal(part) => parts.push(part.to_string_lossy().into_owned()),
                _ => {
                    return Err(StoreError::Invalid {
                        field: "path",
                        reason: format!("{} is not a plain relative path", artifact_path.display()),
                    });
                }
            }
        }
        let joined = parts.join("/");
        let full = match (self.prefix.is_empty(), joined.is_empty()) {
            (true, _) => joined,
            (false, true) => self.prefix.clone(),
            (false, false) => format!("{}/{joined}", self.prefix),
        };
        StorePath::parse(&full).map_err(|e| StoreError::Invalid {
            field: "path",
            reason: format!("{}: {e}", artifact_path.display()),
        })
    }

    /// Stores the bytes under an artifact path; an existing object there is left as it is
    /// (create-only: the same attempt re-uploading after a lost answer is not an error).
    pub async fn put(&self, artifact_path: &Path, bytes: Bytes) -> Result<()> {
        let key = self.key(artifact_path)?;
        let options = PutOptions {
            mode: PutMode::Create,
            ..PutOptions::default()
        };
        match self
            .inner
            .put_opts(&key, PutPayload::from_bytes(bytes), options)
            .await
        {
            Ok(_) | Err(object_store::Error::AlreadyExists { .. }) => Ok(()),
            Err(e) => Err(e.into()),
        }
    }

    /// Uploads a local file or (recursively) a directory to an artifact path.
    pub async fn upload(&self, artifact_path: &Path, local: &Path) -> Result<()> {
        let meta = tokio::fs::metadata(local).await.map_err(io_error(local))?;
        if meta.is_file() {
            let bytes = tokio::fs::read(local).await.map_err(io_error(local))?;
            return self.put(artifact_path, bytes.into()).await;
        }
        let mut pending = vec![(artifact_path.to_path_buf(), local.to_path_buf())];
        while let Some((key_dir, dir)) = pending.pop() {
            let mut entries = tokio::fs::read_dir(&dir).await.map_err(io_error(&dir))?;
            while let Some(entry) = entries.next_entry().await.map_err(io_error(&dir))? {
                let path = entry.path();
                let key = key_dir.join(entry.file_name());
                let kind = entry.file_type().await.map_err(io_error(&path))?;
                if kind.is_dir() {
                    pending.push((key, path));
                } else if kind.is_file() {
                    let bytes = tokio::fs::read(&path).await.map_err(io_error(&path))?;
                    self.put(&key, bytes.into()).await?;
                }
            }
        }
        Ok(())
    }

    /// The whole object at an artifact path.
    pub async fn read(&self, artifact_path: &Path) -> Result<Bytes> {
        let key = self.key(artifact_path)?;
        match self.inner.get(&key).await {
            Ok(got) => Ok(got.bytes().await?),
            Err(object_store::Error::NotFound { .. }) => Err(StoreError::NotFound {
                key: key.to_string(),
            }),
            Err(e) => Err(e.into()),
        }
    }

    /// The object at an artifact path as a stream of chunks, with its size in bytes, for
    /// sending on without holding it whole.
    pub async fn read_stream(
        &self,
        artifact_path: &Path,
    ) -> Result<(u64, BoxStream<'static, Result<Bytes>>)> {
        let key = self.key(artifact_path)?;
        match self.inner.get(&key).await {
            Ok(got) => {
                let size = got.meta.size;
                Ok((size, got.into_stream().map_err(StoreError::from).boxed()))
            }
            Err(object_store::Error::NotFound { .. }) => Err(StoreError::NotFound {
                key: key.to_string(),
            }),
            Err(e) => Err(e.into()),
        }
    }

    /// Every object under an artifact directory, as (path relative to it, size in bytes),
    /// sorted; empty when there is none.
    pub async fn list(&self, artifact_dir: &Path) -> Result<Vec<(PathBuf, u64)>> {
        let key = self.key(artifact_dir)?;
        let base = key.to_string();
        let objects: Vec<_> = self.inner.list(Some(&key)).try_collect().await?;
        let mut found: Vec<(PathBuf, u64)> = objects
            .into_iter()
            .filter_map(|meta| {
                let full = meta.location.to_string();
                let rest = full.strip_prefix(&base)?.strip_prefix('/')?;
                Some((PathBuf::from(rest), meta.size))
            })
            .collect();
        found.sort();
        Ok(found)
    }

    /// Copies every object under an artifact directory into `local` (created); the number of
    /// files copied.
    pub async fn download_dir(&self, artifact_dir: &Path, local: &Path) -> Result<usize> {
        let files = self.list(artifact_dir).await?;
        for (relative, _) in &files {
            let bytes = self.read(&artifact_dir.join(relative)).await?;
            let target = local.join(relative);
            if let Some(parent) = target.parent() {
                tokio::fs::create_dir_all(parent)
                    .await
                    .map_err(io_error(parent))?;
            }
            tokio::fs::write(&target, &bytes)
                .await
                .map_err(io_error(&target))?;
        }
        Ok(files.len())
    }

    /// One request to the store (a listing of its root), for `/readyz` and for failing fast at
    /// start: an unreachable server, a missing bucket or refused credentials show here.
    pub async fn check(&self) -> Result<()> {
        let root = (!self.prefix.is_empty()).then(|| StorePath::from(self.prefix.as_str()));
        self.inner.list_with_delimiter(root.as_ref()).await?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_parse_and_print_back() {
        let file: StoreUrl = "file:///srv/rt/artifacts".parse().unwrap();
        assert_eq!(file, StoreUrl::File("/srv/rt/artifacts".into()));
        assert_eq!(file.to_string(), "file:///srv/rt/artifacts");
        let s3: StoreUrl = "s3://lab-prints/ropetrick/".parse().unwrap();
        assert_eq!(
            s3,
            StoreUrl::S3 {
                bucket: "lab-prints".into(),
                prefix: "ropetrick".into()
            }
        );
        assert_eq!(s3.to_string(), "s3://lab-prints/ropetrick");
        assert_eq!(
            "s3://lab-prints".parse::<StoreUrl>().unwrap().to_string(),
            "s3://lab-prints"
        );
    }

    #[test]
    fn bad_urls_are_refused_naming_the_field_and_the_reason() {
        for (bad, says) in [
            ("", "is empty"),
            ("file://relative/dir", "absolute"),
            ("s3://ab/x", "bucket \"ab\""),
            ("s3://Upper/x", "bucket \"Upper\""),
            ("s3://lab-prints/a/../b", "'..'"),
            ("gs://bucket/x", "unknown scheme \"gs\""),
            ("/srv/artifacts", "not a URL"),
        ] {
            let error = bad.parse::<StoreUrl>().unwrap_err();
            let message = error.to_string();
            assert!(
                message.starts_with("artifact_store: ") && message.contains(says),
                "{bad:?}: {message}"
            );
        }
    }

    #[tokio::test]
    async fn a_file_store_round_trips_files_and_directories_create_only() {
        let data = tempfile::tempdir().unwrap();
        let store = ArtifactStore::open(&StoreUrl::default_for(data.path())).unwrap();
        assert!(store.is_in_place(data.path()));
        store.check().await.unwrap();
        let path = Path::new("artifacts/7/1/result.json");
        store.put(path, Bytes::from_static(b"first")).await.unwrap();
        // Create-only: a second put leaves the first object.
        store
            .put(path, Bytes::from_static(b"second"))
            .await
            .unwrap();
        assert_eq!(
            store.read(path).await.unwrap(),
            Bytes::from_static(b"first")
        );
        assert_eq!(
            std::fs::read(data.path().join(path)).unwrap(),
            b"first",
            "the default store is today's layout"
        );

        let local = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(local.path().join("ckpt/inner")).unwrap();
        std::fs::write(local.path().join("ckpt/a.bin"), b"aa").unwrap();
        std::fs::write(local.path().join("ckpt/inner/b.json"), b"{}").unwrap();
        let dir = Path::new("artifacts/7/1/checkpoint/3");
        store.upload(dir, &local.path().join("ckpt")).await.unwrap();
        assert_eq!(
            store.list(dir).await.unwrap(),
            vec![("a.bin".into(), 2), ("inner/b.json".into(), 2)]
        );
        let back = tempfile::tempdir().unwrap();
        assert_eq!(store.download_dir(dir, back.path()).await.unwrap(), 2);
        assert_eq!(
            std::fs::read(back.path().join("inner/b.json")).unwrap(),
            b"{}"
        );
        assert!(
            store
                .list(Path::new("artifacts/8"))
                .await
                .unwrap()
                .is_empty()
        );
        assert!(matches!(
            store.read(Path::new("artifacts/8/1/result.json")).await,
            Err(StoreError::NotFound { .. })
        ));
    }

    #[test]
    fn keys_outside_the_artifacts_tree_are_refused() {
        let data = tempfile::tempdir().unwrap();
        let store = ArtifactStore::open(&StoreUrl::default_for(data.path())).unwrap();
        for bad in ["ropetrick.db", "artifacts/../ropetrick.db", "/etc/passwd"] {
            assert!(
                matches!(store.key(Path::new(bad)), Err(StoreError::Invalid { .. })),
                "{bad}"
            );
        }
        let elsewhere = tempfile::tempdir().unwrap();
        let other = ArtifactStore::open(&StoreUrl::File(elsewhere.path().into())).unwrap();
        assert!(!other.is_in_place(data.path()));
    }
}
