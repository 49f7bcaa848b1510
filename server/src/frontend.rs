//! The browser app: the repository's `frontend/` directory embedded into the binary (rust-embed;
//! in debug builds it reads the files from disk so the page can be edited without rebuilding),
//! served at `/` with content types from the file extension. `ROPETRICK_FRONTEND_DIR` serves
//! another directory from disk instead. Unknown paths answer 404 problem+json.

use std::path::{Component, Path, PathBuf};

use axum::http::{HeaderValue, Method, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use rust_embed::RustEmbed;

use crate::error::ApiError;

/// The embedded `frontend/` directory.
#[derive(RustEmbed)]
#[folder = "../frontend/"]
struct Assets;

/// The content type for a file name; JavaScript as `text/javascript` (module scripts need it).
pub fn content_type(name: &str) -> &'static str {
    let ext = Path::new(name)
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    match ext.as_str() {
        "html" | "htm" => "text/html; charset=utf-8",
        "js" | "mjs" => "text/javascript; charset=utf-8",
        "css" => "text/css; charset=utf-8",
        "svg" => "image/svg+xml",
        "json" | "map" => "application/json",
        "png" => "image/png",
        "ico" => "image/x-icon",
        "woff2" => "font/woff2",
        "txt" => "text/plain; charset=utf-8",
        _ => mime_guess::from_ext(&ext)
            .first_raw()
            .unwrap_or("application/octet-stream"),
    }
}

fn not_found(path: &str) -> Response {
    ApiError::new(
        StatusCode::NOT_FOUND,
        "not-found",
        "Not found",
        format!("no resource at {path}"),
    )
    .into_response()
}

fn file_response(name: &str, bytes: Vec<u8>) -> Response {
    let mut resp = bytes.into_response();
    resp.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(content_type(name)),
    );
    resp.headers_mut()
        .insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    resp
}

/// Router fallback: a frontend file for GET/HEAD, else 404 (or 405 for other methods).
pub async fn serve_frontend(method: Method, uri: Uri) -> Response {
    let path = uri.path();
    if method != Method::GET && method != Method::HEAD {
        return if path.starts_with("/api/") {
            not_found(path)
        } else {
            ApiError::new(
                StatusCode::METHOD_NOT_ALLOWED,
                "method-not-allowed",
                "Method not allowed",
                format!("{path} only answers GET"),
            )
            .into_response()
        };
    }
    if path.starts_with("/api/") {
        return not_found(path);
    }
    let rel = path.trim_start_matches('/');
    let rel = if rel.is_empty() || rel.ends_with('/') {
        format!("{rel}index.html")
    } else {
        rel.to_string()
    };
    if let Some(dir) = std::env::var_os("ROPETRICK_FRONTEND_DIR") {
        return match safe_join(Path::new(&dir), &rel) {
            Some(p) => match tokio::fs::read(&p).await {
                Ok(bytes) => file_response(&rel, bytes),
                Err(_) => not_found(path),
            },
            None => not_found(path),
        };
    }
    match Assets::get(&rel) {
        Some(file) => file_response(&rel, file.data.into_owned()),
        None => not_found(path),
    }
}

/// `dir/rel` when `rel` has only normal components (no `..`, no absolute path).
fn safe_join(dir: &Path, rel: &str) -> Option<PathBuf> {
    let rel = Path::new(rel);
    rel.components()
        .all(|c| matches!(c, Component::Normal(_)))
        .then(|| dir.join(rel))
}

/// Names of the embedded files (for tests and logs).
pub fn embedded_files() -> Vec<String> {
    Assets::iter().map(|f| f.into_owned()).collect()
}
