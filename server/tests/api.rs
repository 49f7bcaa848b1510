//! The HTTP API over real HTTP (127.0.0.1:0, reqwest) on a real SQLite file: job creation
//! (JSON, multipart), every refused input as problem+json with nothing stored, pagination,
//! SSE with resume, cancel, token auth, 413, results, OpenAPI, metrics and the frontend; and on
//! PostgreSQL, SSE streams woken by the database's notifications and `/readyz` naming it.

#[path = "../../crates/jobs/tests/support/mod.rs"]
mod support;

use std::time::Duration;

use jobs::{ArtifactKind, Progress, Queue};
use reqwest::StatusCode;
use reqwest::header::CONTENT_TYPE;
use serde_json::{Value, json};
use server::{Server, ServerConfig};

struct Running {
    base: String,
    queue: Queue,
    data_dir: tempfile::TempDir,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<anyhow::Result<()>>,
    http: reqwest::Client,
}

impl Running {
    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    async fn stored_jobs(&self) -> usize {
        self.queue
            .list(&jobs::ListQuery {
                limit: 500,
                ..Default::default()
            })
            .await
            .unwrap()
            .len()
    }

    async fn stop(mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        tokio::time::timeout(Duration::from_secs(10), self.task)
            .await
            .expect("server stops within 10 s")
            .unwrap()
            .unwrap();
    }
}

async fn start_with(edit: impl FnOnce(&mut ServerConfig)) -> Running {
    let data_dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::new("127.0.0.1:0".parse().unwrap(), data_dir.path().into());
    config.api_token = None;
    config.sse_poll = Duration::from_millis(20);
    edit(&mut config);
    let server = Server::bind(config).await.unwrap();
    let addr = server.local_addr().unwrap();
    let queue = server.state().queue.clone();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(server.run(async {
        let _ = rx.await;
    }));
    Running {
        base: format!("http://{addr}"),
        queue,
        data_dir,
        stop: Some(tx),
        task,
        http: reqwest::Client::new(),
    }
}

async fn start() -> Running {
    start_with(|_| {}).await
}

const SVG: &str = r#"<svg xmlns="http://www.w3.org/2000/svg" width="50mm" height="20mm" viewBox="0 0 50 20"><path d="M0 10 C 10 0, 20 20, 30 10 S 50 0, 50 10" fill="none" stroke="black"/></svg>"#;

async fn assert_problem(resp: reqwest::Response, status: StatusCode, field: &str) -> Value {
    assert_eq!(resp.status(), status, "status");
    let ct = resp.headers()[CONTENT_TYPE].to_str().unwrap().to_string();
    assert!(
        ct.starts_with("application/problem+json"),
        "content type {ct}"
    );
    let body: Value = resp.json().await.unwrap();
    assert_eq!(body["status"], status.as_u16(), "{body}");
    assert!(
        body["type"].as_str().unwrap().starts_with("/problems/"),
        "{body}"
    );
    assert!(!body["detail"].as_str().unwrap().is_empty(), "{body}");
    assert_eq!(body["field"], field, "{body}");
    body
}

async fn post_json(r: &Running, body: &Value) -> reqwest::Response {
    r.http
        .post(r.url("/api/jobs"))
        .json(body)
        .send()
        .await
        .unwrap()
}

#[tokio::test]
async fn a_json_job_is_created_stored_normalised_and_listed() {
    let r = start().await;
    let resp = post_json(
        &r,
        &json!({"target": {"preset": "line"}, "training": {"episodes": 3}}),
    )
    .await;
    assert_eq!(resp.status(), StatusCode::CREATED);
    let location = resp.headers()["location"].to_str().unwrap().to_string();
    let job: Value = resp.json().await.unwrap();
    assert_eq!(location, format!("/api/jobs/{}", job["id"]));
    assert_eq!(job["state"], "queued");
    assert_eq!(job["spec"]["training"]["episodes"], 3);
    assert_eq!(
        job["spec"]["fluid"]["viscosity_pa_s"], 97.0,
        "defaults are explicit"
    );
    let got: Value = r
        .http
        .get(r.url(&location))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(got["id"], job["id"]);
    assert_eq!(got["links"]["events"], format!("{location}/events"));
    assert_eq!(r.stored_jobs().await, 1);
    r.stop().await;
}

#[tokio::test]
async fn every_bad_input_is_a_problem_naming_the_field_and_stores_nothing() {
    let r = start().await;
    let cases: Vec<(&str, reqwest::RequestBuilder, StatusCode, &str)> = vec![
        (
            "malformed JSON",
            r.http
                .post(r.url("/api/jobs"))
                .header(CONTENT_TYPE, "application/json")
                .body("{\"target\": "),
            StatusCode::BAD_REQUEST,
            "(body)",
        ),
        (
            "empty body",
            r.http
                .post(r.url("/api/jobs"))
                .header(CONTENT_TYPE, "application/json"),
            StatusCode::BAD_REQUEST,
            "(body)",
        ),
        (
            "not an object",
            r.http.post(r.url("/api/jobs")).json(&json!([1, 2])),
            StatusCode::UNPROCESSABLE_ENTITY,
            "(body)",
        ),
        (
            "unknown top-level field",
            r.http
                .post(r.url("/api/jobs"))
                .json(&json!({"target": {"preset": "line"}, "colour": "red"})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "colour",
        ),
        (
            "unknown nested field",
            r.http
                .post(r.url("/api/jobs"))
                .json(&json!({"target": {"preset": "line"}, "nozzle": {"speed": 1}})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "nozzle.speed",
        ),
        (
            "missing target",
            r.http
                .post(r.url("/api/jobs"))
                .json(&json!({"training": {"episodes": 3}})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "target",
        ),
        (
            "out-of-range height",
            r.http
                .post(r.url("/api/jobs"))
                .json(&json!({"target": {"preset": "line"}, "nozzle": {"height_m": 3.0}})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "nozzle.height_m",
        ),
        (
            "out-of-range episodes",
            r.http
                .post(r.url("/api/jobs"))
                .json(&json!({"target": {"preset": "line"}, "training": {"episodes": 0, "init": "scratch"}})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "training.episodes",
        ),
        (
            "wrong type",
            r.http
                .post(r.url("/api/jobs"))
                .json(&json!({"target": {"preset": "line"}, "training": {"seed": "x"}})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "training.seed",
        ),
        (
            "unknown preset",
            r.http
                .post(r.url("/api/jobs"))
                .json(&json!({"target": {"preset": "teapot"}})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "target.preset",
        ),
        (
            "bad SVG",
            r.http
                .post(r.url("/api/jobs"))
                .json(&json!({"target": {"svg": "<svg><path d=\"M0 0 L"}})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "target.svg",
        ),
        (
            "too few points",
            r.http
                .post(r.url("/api/jobs"))
                .json(&json!({"target": {"points_m": [[0.0, 0.0]]}})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "target.points_m",
        ),
        (
            "overflowing coordinate (not finite)",
            r.http
                .post(r.url("/api/jobs"))
                .header(CONTENT_TYPE, "application/json")
                .body(r#"{"target": {"points_m": [[0, 0], [1e999, 0]]}}"#),
            StatusCode::BAD_REQUEST,
            "(body)",
        ),
        (
            "non-finite CSV coordinate",
            r.http
                .post(r.url("/api/jobs"))
                .json(&json!({"target": {"csv": "x_m,y_m\n0,0\nNaN,0.01\n0.02,0\n"}})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "target.csv line 3 x",
        ),
        (
            "target bigger than the bed",
            r.http
                .post(r.url("/api/jobs"))
                .json(&json!({"target": {"points_m": [[0, 0], [0.5, 0]]}})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "fit.width_m",
        ),
        (
            "unknown machine field",
            r.http
                .post(r.url("/api/jobs"))
                .json(&json!({"target": {"preset": "line"}, "machine": {"warp": 9}})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "machine.warp",
        ),
        (
            "text/plain body",
            r.http
                .post(r.url("/api/jobs"))
                .header(CONTENT_TYPE, "text/plain")
                .body("hello"),
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "Content-Type",
        ),
        (
            "multipart without a target file",
            r.http
                .post(r.url("/api/jobs"))
                .multipart(reqwest::multipart::Form::new().text("spec", "{}")),
            StatusCode::UNPROCESSABLE_ENTITY,
            "target",
        ),
        (
            "multipart with a bad spec part",
            r.http.post(r.url("/api/jobs")).multipart(
                reqwest::multipart::Form::new()
                    .part(
                        "target",
                        reqwest::multipart::Part::text(SVG).file_name("t.svg"),
                    )
                    .text("spec", "{\"nozzle\": {\"dof\": []}}"),
            ),
            StatusCode::UNPROCESSABLE_ENTITY,
            "nozzle.dof",
        ),
        (
            "multipart with a target inside spec too",
            r.http.post(r.url("/api/jobs")).multipart(
                reqwest::multipart::Form::new()
                    .part(
                        "target",
                        reqwest::multipart::Part::text(SVG).file_name("t.svg"),
                    )
                    .text("spec", "{\"target\": {\"preset\": \"line\"}}"),
            ),
            StatusCode::UNPROCESSABLE_ENTITY,
            "spec.target",
        ),
        (
            "multipart with an unreadable SVG file",
            r.http
                .post(r.url("/api/jobs"))
                .multipart(reqwest::multipart::Form::new().part(
                    "target",
                    reqwest::multipart::Part::text("<svg><g>").file_name("t.svg"),
                )),
            StatusCode::UNPROCESSABLE_ENTITY,
            "target.svg",
        ),
        (
            "bad Idempotency-Key",
            r.http
                .post(r.url("/api/jobs"))
                .header("Idempotency-Key", "")
                .json(&json!({"target": {"preset": "line"}})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "Idempotency-Key",
        ),
    ];
    for (name, req, status, field) in cases {
        let resp = req.send().await.unwrap();
        let got = resp.status();
        let body = resp.text().await.unwrap();
        assert_eq!(got, status, "{name}: {body}");
        let v: Value =
            serde_json::from_str(&body).unwrap_or_else(|_| panic!("{name}: not JSON: {body}"));
        assert_eq!(v["field"], field, "{name}: {v}");
        assert_eq!(v["status"], status.as_u16(), "{name}: {v}");
    }
    // And the content type, checked once more on a representative case.
    assert_problem(
        post_json(&r, &json!({"target": {"preset": "teapot"}})).await,
        StatusCode::UNPROCESSABLE_ENTITY,
        "target.preset",
    )
    .await;
    assert_eq!(
        r.stored_jobs().await,
        0,
        "nothing stored for refused requests"
    );

    assert_problem(
        r.http.get(r.url("/api/jobs/4242")).send().await.unwrap(),
        StatusCode::NOT_FOUND,
        "id",
    )
    .await;
    assert_problem(
        r.http.get(r.url("/api/jobs/abc")).send().await.unwrap(),
        StatusCode::NOT_FOUND,
        "id",
    )
    .await;
    assert_problem(
        r.http
            .post(r.url("/api/jobs/4242/cancel"))
            .send()
            .await
            .unwrap(),
        StatusCode::NOT_FOUND,
        "id",
    )
    .await;
    let resp = r.http.get(r.url("/api/nothing-here")).send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::NOT_FOUND);
    assert!(
        resp.headers()[CONTENT_TYPE]
            .to_str()
            .unwrap()
            .starts_with("application/problem+json")
    );
    let resp = r.http.delete(r.url("/api/jobs")).send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::METHOD_NOT_ALLOWED);
    assert!(
        resp.headers()[CONTENT_TYPE]
            .to_str()
            .unwrap()
            .starts_with("application/problem+json")
    );
    r.stop().await;
}

#[tokio::test]
async fn a_body_over_the_limit_is_413_problem_and_stores_nothing() {
    let r = start_with(|c| c.max_body_bytes = 4096).await;
    let big = format!(r#"{{"target": {{"svg": "{}"}}}}"#, "x".repeat(10_000));
    let resp = r
        .http
        .post(r.url("/api/jobs"))
        .header(CONTENT_TYPE, "application/json")
        .body(big.clone())
        .send()
        .await
        .unwrap();
    assert_problem(resp, StatusCode::PAYLOAD_TOO_LARGE, "(body)").await;
    // A multipart upload over the limit too.
    let form = reqwest::multipart::Form::new().part(
        "target",
        reqwest::multipart::Part::text(big).file_name("t.svg"),
    );
    let resp = r
        .http
        .post(r.url("/api/jobs"))
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_problem(resp, StatusCode::PAYLOAD_TOO_LARGE, "(body)").await;
    assert_eq!(r.stored_jobs().await, 0);
    r.stop().await;
}

#[tokio::test]
async fn multipart_svg_and_csv_uploads_create_jobs() {
    let r = start().await;
    let form = reqwest::multipart::Form::new()
        .part(
            "target",
            reqwest::multipart::Part::text(SVG).file_name("wave.svg"),
        )
        .text(
            "spec",
            r#"{"fit": {"width_m": 0.04}, "training": {"episodes": 2}}"#,
        );
    let resp = r
        .http
        .post(r.url("/api/jobs"))
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::CREATED);
    let job: Value = resp.json().await.unwrap();
    assert!(
        job["spec"]["target"]["svg"]
            .as_str()
            .unwrap()
            .contains("<svg")
    );
    assert_eq!(job["spec"]["fit"]["width_m"], 0.04);

    let csv = "x_mm,y_mm\n0,0\n10,5\n20,0\n30,5\n";
    let form = reqwest::multipart::Form::new().part(
        "target",
        reqwest::multipart::Part::text(csv).file_name("path.csv"),
    );
    let resp = r
        .http
        .post(r.url("/api/jobs"))
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::CREATED);
    let job: Value = resp.json().await.unwrap();
    assert_eq!(job["spec"]["target"]["csv"], csv);
    assert_eq!(r.stored_jobs().await, 2);
    r.stop().await;
}

#[tokio::test]
async fn idempotency_key_returns_the_same_job_and_refuses_another_spec() {
    let r = start().await;
    let send = |spec: Value| {
        r.http
            .post(r.url("/api/jobs"))
            .header("Idempotency-Key", "k-1")
            .json(&spec)
            .send()
    };
    let a = send(json!({"target": {"preset": "line"}})).await.unwrap();
    assert_eq!(a.status(), StatusCode::CREATED);
    let a: Value = a.json().await.unwrap();
    let b = send(json!({"target": {"preset": "line"}})).await.unwrap();
    assert_eq!(b.status(), StatusCode::OK);
    let b: Value = b.json().await.unwrap();
    assert_eq!(a["id"], b["id"]);
    let c = send(json!({"target": {"preset": "circle"}})).await.unwrap();
    assert_problem(c, StatusCode::CONFLICT, "Idempotency-Key").await;
    assert_eq!(r.stored_jobs().await, 1);
    r.stop().await;
}

#[tokio::test]
async fn the_job_list_pages_with_a_cursor_and_filters_by_state() {
    let r = start().await;
    let mut ids = vec![];
    for seed in 0..5 {
        let job: Value = post_json(
            &r,
            &json!({"target": {"preset": "line"}, "training": {"seed": seed}}),
        )
        .await
        .json()
        .await
        .unwrap();
        ids.push(job["id"].as_i64().unwrap());
    }
    let mut seen = vec![];
    let mut url = r.url("/api/jobs?limit=2");
    let mut pages = 0;
    loop {
        let resp = r.http.get(&url).send().await.unwrap();
        assert_eq!(resp.status(), StatusCode::OK);
        let link = resp
            .headers()
            .get("link")
            .map(|v| v.to_str().unwrap().to_string());
        let page: Value = resp.json().await.unwrap();
        pages += 1;
        seen.extend(
            page["items"]
                .as_array()
                .unwrap()
                .iter()
                .map(|j| j["id"].as_i64().unwrap()),
        );
        match page["next"].as_str() {
            Some(next) => {
                assert_eq!(link.unwrap(), format!("<{next}>; rel=\"next\""));
                url = r.url(next);
            }
            None => {
                assert!(link.is_none());
                break;
            }
        }
    }
    let mut expected = ids.clone();
    expected.reverse();
    assert_eq!(seen, expected, "newest first, no gaps, no repeats");
    assert_eq!(pages, 3);

    r.http
        .post(r.url(&format!("/api/jobs/{}/cancel", ids[1])))
        .send()
        .await
        .unwrap();
    let page: Value = r
        .http
        .get(r.url("/api/jobs?state=cancelled"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let only: Vec<i64> = page["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_i64().unwrap())
        .collect();
    assert_eq!(only, vec![ids[1]]);
    for (query, field) in [
        ("state=done", "state"),
        ("limit=0", "limit"),
        ("limit=1000", "limit"),
        ("after=zzz", "after"),
    ] {
        let resp = r
            .http
            .get(r.url(&format!("/api/jobs?{query}")))
            .send()
            .await
            .unwrap();
        assert_problem(resp, StatusCode::UNPROCESSABLE_ENTITY, field).await;
    }
    r.stop().await;
}

#[tokio::test]
async fn cancel_of_a_queued_job_is_immediate_and_of_a_finished_one_is_409() {
    let r = start().await;
    let job: Value = post_json(&r, &json!({"target": {"preset": "line"}}))
        .await
        .json()
        .await
        .unwrap();
    let cancel = r.url(&format!("/api/jobs/{}/cancel", job["id"]));
    let resp = r.http.post(&cancel).send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    let after: Value = resp.json().await.unwrap();
    assert_eq!(after["state"], "cancelled");
    assert_problem(
        r.http.post(&cancel).send().await.unwrap(),
        StatusCode::CONFLICT,
        "id",
    )
    .await;

    // A running job: the flag is set, the worker sees it on its next heartbeat.
    let job: Value = post_json(&r, &json!({"target": {"preset": "line"}}))
        .await
        .json()
        .await
        .unwrap();
    let claimed = r.queue.claim("test-worker").await.unwrap().unwrap();
    assert_eq!(claimed.id, job["id"].as_i64().unwrap());
    let resp = r
        .http
        .post(r.url(&format!("/api/jobs/{}/cancel", job["id"])))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::ACCEPTED);
    let body: Value = resp.json().await.unwrap();
    assert_eq!(
        (body["state"].as_str(), body["cancel_requested"].as_bool()),
        (Some("running"), Some(true))
    );
    assert!(
        r.queue
            .heartbeat(&claimed.lease())
            .await
            .unwrap()
            .cancel_requested
    );
    r.stop().await;
}

/// Reads SSE frames from a response until `n` frames with an id or a `done` event arrived.
async fn read_sse(resp: &mut reqwest::Response, want: usize) -> Vec<(String, String, Value)> {
    let mut buf = String::new();
    let mut out = vec![];
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while out.len() < want {
        let chunk = tokio::time::timeout_at(deadline, resp.chunk())
            .await
            .expect("SSE event within 10 s")
            .unwrap();
        let Some(chunk) = chunk else { break };
        buf.push_str(&String::from_utf8_lossy(&chunk));
        while let Some(end) = buf.find("\n\n") {
            let frame: String = buf.drain(..end + 2).collect();
            let (mut id, mut event, mut data) = (String::new(), String::new(), String::new());
            for line in frame.lines() {
                if let Some(v) = line.strip_prefix("id:") {
                    id = v.trim().into();
                } else if let Some(v) = line.strip_prefix("event:") {
                    event = v.trim().into();
                } else if let Some(v) = line.strip_prefix("data:") {
                    data.push_str(v.trim());
                }
            }
            if !event.is_empty() {
                out.push((
                    id,
                    event,
                    serde_json::from_str(&data).unwrap_or(Value::Null),
                ));
            }
        }
    }
    out
}

#[tokio::test]
async fn sse_streams_state_and_progress_and_resumes_with_last_event_id() {
    let r = start().await;
    let job: Value = post_json(&r, &json!({"target": {"preset": "line"}}))
        .await
        .json()
        .await
        .unwrap();
    let id = job["id"].as_i64().unwrap();
    let claimed = r.queue.claim("w").await.unwrap().unwrap();
    for episode in 1..=3 {
        r.queue
            .progress(
                &claimed.lease(),
                &Progress {
                    episode,
                    episodes: 10,
                    best_reward: Some(-1.0 / f64::from(episode)),
                    payload: json!({"episode_return": -1.0}),
                },
            )
            .await
            .unwrap();
    }
    let events_url = r.url(&format!("/api/jobs/{id}/events"));
    let mut resp = r.http.get(&events_url).send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    assert!(
        resp.headers()[CONTENT_TYPE]
            .to_str()
            .unwrap()
            .starts_with("text/event-stream")
    );
    let first = read_sse(&mut resp, 5).await;
    let kinds: Vec<&str> = first.iter().map(|(_, e, _)| e.as_str()).collect();
    assert_eq!(
        kinds,
        vec!["state", "state", "progress", "progress", "progress"]
    );
    assert_eq!(first[0].2["payload"]["state"], "queued");
    assert_eq!(first[1].2["payload"]["state"], "running");
    assert_eq!(first[4].2["payload"]["episode"], 3);
    drop(resp);

    // Resume after the first progress event: only the two later ones, then live ones.
    let resume_from = first[2].0.clone();
    let mut resp = r
        .http
        .get(&events_url)
        .header("Last-Event-ID", &resume_from)
        .send()
        .await
        .unwrap();
    let live_writer = {
        let q = r.queue.clone();
        let lease = claimed.lease();
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(100)).await;
            q.finish_succeeded(&lease).await.unwrap();
        })
    };
    let rest = read_sse(&mut resp, 10).await;
    live_writer.await.unwrap();
    let kinds: Vec<&str> = rest.iter().map(|(_, e, _)| e.as_str()).collect();
    assert_eq!(
        kinds,
        vec!["progress", "progress", "state", "done"],
        "{rest:?}"
    );
    assert_eq!(rest[0].2["payload"]["episode"], 2);
    assert_eq!(rest[2].2["payload"]["state"], "succeeded");
    assert_eq!(rest[3].2["state"], "succeeded");
    let ids: Vec<i64> = rest[..3]
        .iter()
        .map(|(i, _, _)| i.parse().unwrap())
        .collect();
    assert!(ids.windows(2).all(|w| w[0] < w[1]) && ids[0] > resume_from.parse::<i64>().unwrap());

    // `?after=` works like the header; bad values are 422.
    let mut resp = r
        .http
        .get(format!("{events_url}?after={}", ids[1]))
        .send()
        .await
        .unwrap();
    let tail = read_sse(&mut resp, 2).await;
    assert_eq!(tail[0].1, "state");
    let resp = r
        .http
        .get(&events_url)
        .header("Last-Event-ID", "x")
        .send()
        .await
        .unwrap();
    assert_problem(resp, StatusCode::UNPROCESSABLE_ENTITY, "Last-Event-ID").await;
    assert_problem(
        r.http
            .get(r.url("/api/jobs/999/events"))
            .send()
            .await
            .unwrap(),
        StatusCode::NOT_FOUND,
        "id",
    )
    .await;
    r.stop().await;
}

#[tokio::test]
async fn an_open_sse_stream_does_not_block_shutdown() {
    let r = start().await;
    let job: Value = post_json(&r, &json!({"target": {"preset": "line"}}))
        .await
        .json()
        .await
        .unwrap();
    let mut resp = r
        .http
        .get(r.url(&format!("/api/jobs/{}/events", job["id"])))
        .send()
        .await
        .unwrap();
    let first = read_sse(&mut resp, 1).await;
    assert_eq!(first[0].1, "state");
    r.stop().await; // panics if the server does not stop within 10 s
}

#[tokio::test]
async fn with_a_token_every_write_needs_it_and_reads_do_not() {
    let r = start_with(|c| c.api_token = Some("s3cret".into())).await;
    let spec = json!({"target": {"preset": "line"}});
    let resp = r
        .http
        .post(r.url("/api/jobs"))
        .json(&spec)
        .send()
        .await
        .unwrap();
    assert!(
        resp.headers()["www-authenticate"]
            .to_str()
            .unwrap()
            .starts_with("Bearer")
    );
    assert_problem(resp, StatusCode::UNAUTHORIZED, "Authorization").await;
    let resp = r
        .http
        .post(r.url("/api/jobs"))
        .bearer_auth("wrong")
        .json(&spec)
        .send()
        .await
        .unwrap();
    assert_problem(resp, StatusCode::UNAUTHORIZED, "Authorization").await;
    let resp = r
        .http
        .post(r.url("/api/jobs/1/cancel"))
        .send()
        .await
        .unwrap();
    assert_problem(resp, StatusCode::UNAUTHORIZED, "Authorization").await;
    assert_eq!(r.stored_jobs().await, 0);
    let resp = r
        .http
        .post(r.url("/api/jobs"))
        .bearer_auth("s3cret")
        .json(&spec)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::CREATED);
    assert_eq!(
        r.http
            .get(r.url("/api/jobs"))
            .send()
            .await
            .unwrap()
            .status(),
        StatusCode::OK
    );
    assert_eq!(
        r.http
            .get(r.url("/api/jobs/1"))
            .send()
            .await
            .unwrap()
            .status(),
        StatusCode::OK
    );
    r.stop().await;
}

/// Record each (kind, file under `rel`) as an artifact of the lease, then mark the job succeeded.
async fn succeed_with(
    r: &Running,
    lease: &jobs::Lease,
    rel: &std::path::Path,
    artifacts: &[(ArtifactKind, &str)],
) {
    for (kind, file) in artifacts {
        r.queue
            .add_artifact(lease, *kind, rel.join(file))
            .await
            .unwrap();
    }
    r.queue.finish_succeeded(lease).await.unwrap();
}

#[tokio::test]
async fn a_traced_print_is_laid_over_the_target_compared_and_stored_and_a_bad_one_refused() {
    let r = start().await;
    let job: Value = post_json(&r, &json!({"target": {"preset": "line"}}))
        .await
        .json()
        .await
        .unwrap();
    let id = job["id"].as_i64().unwrap();
    let prints = format!("/api/jobs/{id}/prints");
    let wave: Vec<[f64; 2]> = (0..=200)
        .map(|i| {
            let x = i as f64 * 1e-4;
            [x, 0.003 * (x * 300.0).sin()]
        })
        .collect();
    // Not finished yet: nothing to compare with.
    let resp = r
        .http
        .post(r.url(&prints))
        .json(&json!({"trace": {"points_m": wave}}))
        .send()
        .await
        .unwrap();
    assert_problem(resp, StatusCode::CONFLICT, "id").await;

    // A result whose delivered deposit runs 0.5 mm above the target.
    let claimed = r.queue.claim("w").await.unwrap().unwrap();
    let lease = claimed.lease();
    let rel = jobs::artifact_rel_dir(id, claimed.attempt);
    let dir = r.data_dir.path().join(&rel);
    std::fs::create_dir_all(&dir).unwrap();
    let deposited: Vec<[f64; 4]> = wave
        .iter()
        .map(|p| [p[0], p[1] + 5e-4, 0.0, 1e-4])
        .collect();
    let result = json!({
        "target": {"points_m": wave, "bridge": vec![false; wave.len() - 1]},
        "delivered": {"controller": "follow-tangent", "composite_score_m": 0.001},
        "target_heading_rad": 0.2,
        "policy": {"name": "policy", "deposited": [[0.0, 0.0, 0.0, 0.0], [0.01, 0.0, 0.1, 0.0]]},
        "baselines": [{"name": "follow-tangent", "deposited": deposited}],
    });
    std::fs::write(dir.join("result.json"), result.to_string()).unwrap();
    succeed_with(&r, &lease, &rel, &[(ArtifactKind::Result, "result.json")]).await;

    // The trace: the target turned by 0.5 rad and moved, as a photo of the print would give it.
    let (s, c) = 0.5f64.sin_cos();
    let trace: Vec<[f64; 2]> = wave
        .iter()
        .map(|p| [c * p[0] - s * p[1] + 0.03, s * p[0] + c * p[1] + 0.01])
        .collect();
    let resp = r
        .http
        .post(r.url(&prints))
        .json(&json!({"trace": {"points_m": trace}, "label": "first try"}))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::CREATED);
    assert_eq!(resp.headers()["location"], prints.as_str());
    let stored: Value = resp.json().await.unwrap();
    let cmp = &stored["comparison"];
    assert_eq!(stored["label"], "first try");
    // `ropetrick target` moves a trace to start at (0, 0) first; the fit undoes the rest.
    assert!(cmp["fit"]["rms_m"].as_f64().unwrap() < 1e-6, "{cmp}");
    // The fit turns it back by 0.5 rad onto the simulator's frame; the drawing as given is
    // that frame turned by the heading, 0.2 rad, so against the drawing the turn is 0.3 rad.
    let turn = cmp["fit"]["rotation_rad"].as_f64().unwrap();
    assert!((turn + 0.5).abs() < 1e-6, "{cmp}");
    let from_drawing = cmp["fit"]["rotation_from_drawing_rad"].as_f64().unwrap();
    assert!((from_drawing + 0.3).abs() < 1e-6, "{cmp}");
    assert!(
        cmp["vs_target"]["mean_deviation_m"].as_f64().unwrap() < 1e-6,
        "{cmp}"
    );
    let vs_sim = cmp["vs_simulation"]["mean_deviation_m"].as_f64().unwrap();
    assert!((vs_sim - 5e-4).abs() < 5e-5, "{vs_sim}");
    assert_eq!(cmp["simulated_controller"], "follow-tangent");

    // Multipart: an SVG file as the trace, fitted to a width.
    let form = reqwest::multipart::Form::new()
        .part(
            "trace",
            reqwest::multipart::Part::text(SVG).file_name("print.svg"),
        )
        .text("fit_width_m", "0.02");
    let resp = r
        .http
        .post(r.url(&prints))
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::CREATED);

    // Bad traces name their field and store nothing.
    for (body, field) in [
        (
            json!({"trace": {"points_m": [[0.0, 0.0]]}}),
            "trace.points_m",
        ),
        (json!({"trace": {"svg": "<svg"}}), "trace.svg"),
        (
            json!({"trace": {"points_m": trace}, "fit": {"width_m": -1}}),
            "fit.width_m",
        ),
        (
            json!({"trace": {"points_m": trace}, "label": "x".repeat(201)}),
            "label",
        ),
        (json!({"trace": {"points_m": trace}, "scale": 2}), "scale"),
    ] {
        let resp = r
            .http
            .post(r.url(&prints))
            .json(&body)
            .send()
            .await
            .unwrap();
        assert_problem(resp, StatusCode::UNPROCESSABLE_ENTITY, field).await;
    }
    let list: Value = r
        .http
        .get(r.url(&prints))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list.as_array().unwrap().len(), 2, "{list}");
    assert_eq!(list[0]["id"], stored["id"]);
    let resp = r
        .http
        .get(r.url(&format!("/api/jobs/{}/prints", id + 100)))
        .send()
        .await
        .unwrap();
    assert_problem(resp, StatusCode::NOT_FOUND, "id").await;
    r.stop().await;
}

#[tokio::test]
async fn results_are_served_once_the_job_succeeded() {
    let r = start().await;
    let job: Value = post_json(&r, &json!({"target": {"preset": "line"}}))
        .await
        .json()
        .await
        .unwrap();
    let id = job["id"].as_i64().unwrap();
    let base = format!("/api/jobs/{id}");
    for path in ["result", "gcode", "pattern.svg", "policy"] {
        let resp = r
            .http
            .get(r.url(&format!("{base}/{path}")))
            .send()
            .await
            .unwrap();
        assert_problem(resp, StatusCode::CONFLICT, "id").await;
    }
    let claimed = r.queue.claim("w").await.unwrap().unwrap();
    let lease = claimed.lease();
    let rel = jobs::artifact_rel_dir(id, claimed.attempt);
    let dir = r.data_dir.path().join(&rel);
    std::fs::create_dir_all(dir.join("checkpoint")).unwrap();
    std::fs::write(dir.join("checkpoint/policy.pt"), b"weights").unwrap();
    std::fs::write(
        dir.join("result.json"),
        br#"{"policy": {"metrics": {"reward": -0.1}}}"#,
    )
    .unwrap();
    std::fs::write(dir.join("path.gcode"), b"G21\nG90\nG1 X1 Y1 F600\n").unwrap();
    std::fs::write(dir.join("pattern.svg"), SVG).unwrap();
    r.queue
        .add_artifact(&lease, ArtifactKind::Checkpoint, rel.join("checkpoint"))
        .await
        .unwrap();
    // The checkpoint is downloadable while the job runs.
    let resp = r
        .http
        .get(r.url(&format!("{base}/policy")))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    assert_eq!(resp.headers()[CONTENT_TYPE], "application/x-tar");
    let tar_bytes = resp.bytes().await.unwrap();
    let mut archive = tar::Archive::new(&tar_bytes[..]);
    let names: Vec<String> = archive
        .entries()
        .unwrap()
        .map(|e| e.unwrap().path().unwrap().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.iter().any(|n| n == "checkpoint/policy.pt"),
        "{names:?}"
    );
    succeed_with(
        &r,
        &lease,
        &rel,
        &[
            (ArtifactKind::Result, "result.json"),
            (ArtifactKind::Gcode, "path.gcode"),
            (ArtifactKind::PatternSvg, "pattern.svg"),
        ],
    )
    .await;

    let result: Value = r
        .http
        .get(r.url(&format!("{base}/result")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(result["policy"]["metrics"]["reward"], -0.1);
    let resp = r
        .http
        .get(r.url(&format!("{base}/gcode")))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    assert!(
        resp.headers()["content-disposition"]
            .to_str()
            .unwrap()
            .starts_with("attachment")
    );
    assert!(resp.text().await.unwrap().starts_with("G21"));
    let resp = r
        .http
        .get(r.url(&format!("{base}/pattern.svg")))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.headers()[CONTENT_TYPE], "image/svg+xml");
    r.stop().await;
}

#[tokio::test]
async fn each_controllers_gcode_is_served_by_name_once_the_job_succeeded() {
    let r = start().await;
    let mut ids = Vec::new();
    for _ in 0..2 {
        let job: Value = post_json(&r, &json!({"target": {"preset": "line"}}))
            .await
            .json()
            .await
            .unwrap();
        ids.push(job["id"].as_i64().unwrap());
    }
    let (id, old_id) = (ids[0], ids[1]);
    let gcode = |id: i64, controller: Option<&str>| {
        let mut url = reqwest::Url::parse(&r.url(&format!("/api/jobs/{id}/gcode"))).unwrap();
        if let Some(c) = controller {
            url.query_pairs_mut().append_pair("controller", c);
        }
        r.http.get(url).send()
    };

    // Claimed (running): 409 with or without a controller, like the other result files.
    let claimed = r.queue.claim("w").await.unwrap().unwrap();
    assert_eq!(claimed.id, id);
    let lease = claimed.lease();
    for controller in [None, Some("follow-tangent"), Some("../result")] {
        let resp = gcode(id, controller).await.unwrap();
        assert_problem(resp, StatusCode::CONFLICT, "id").await;
    }
    let rel = jobs::artifact_rel_dir(id, claimed.attempt);
    let dir = r.data_dir.path().join(&rel);
    std::fs::create_dir_all(dir.join("gcode/nested.gcode")).unwrap();
    std::fs::write(
        dir.join("result.json"),
        br#"{"policy": {"name": "policy"}}"#,
    )
    .unwrap();
    std::fs::write(dir.join("path.gcode"), b"; delivered\nG21\n").unwrap();
    std::fs::write(dir.join("gcode/follow.gcode"), b"; follow\nG21\n").unwrap();
    std::fs::write(
        dir.join("gcode/follow-tangent.gcode"),
        b"; follow-tangent\nG21\n",
    )
    .unwrap();
    std::fs::write(dir.join("gcode/notes.txt"), b"not a controller").unwrap();
    succeed_with(
        &r,
        &lease,
        &rel,
        &[
            (ArtifactKind::Result, "result.json"),
            (ArtifactKind::Gcode, "path.gcode"),
            (ArtifactKind::ControllerGcode, "gcode"),
        ],
    )
    .await;

    let resp = gcode(id, Some("follow-tangent")).await.unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    assert!(
        resp.headers()[CONTENT_TYPE]
            .to_str()
            .unwrap()
            .starts_with("text/x-gcode")
    );
    assert_eq!(
        resp.headers()["content-disposition"],
        format!("attachment; filename=\"ropetrick-job-{id}-follow-tangent.gcode\"").as_str()
    );
    assert_eq!(resp.text().await.unwrap(), "; follow-tangent\nG21\n");
    let resp = gcode(id, None).await.unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    assert_eq!(
        resp.headers()["content-disposition"],
        format!("attachment; filename=\"ropetrick-job-{id}.gcode\"").as_str()
    );
    assert_eq!(resp.text().await.unwrap(), "; delivered\nG21\n");

    // Unknown, malformed and path-like names: 404 naming `controller`, listing those there are.
    for bad in [
        "refine",
        "../result",
        "../path",
        "nested",
        "notes",
        "Follow",
        "",
        "follow.gcode",
        "/etc/passwd",
        &"a".repeat(33),
    ] {
        let resp = gcode(id, Some(bad)).await.unwrap();
        let body = assert_problem(resp, StatusCode::NOT_FOUND, "controller").await;
        assert_eq!(body["errors"][0]["field"], "controller", "{body}");
        let detail = body["detail"].as_str().unwrap();
        assert!(
            detail.ends_with("available: follow, follow-tangent"),
            "{bad:?}: {detail}"
        );
    }
    // Two values of the parameter are a malformed query: 400, not 500.
    let resp = r
        .http
        .get(r.url(&format!(
            "/api/jobs/{id}/gcode?controller=follow&controller=policy"
        )))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::BAD_REQUEST);
    assert!(
        resp.headers()[CONTENT_TYPE]
            .to_str()
            .unwrap()
            .starts_with("application/problem+json")
    );

    // A job that succeeded without per-controller G-code: the delivered file only.
    let claimed = r.queue.claim("w").await.unwrap().unwrap();
    assert_eq!(claimed.id, old_id);
    let lease = claimed.lease();
    let rel = jobs::artifact_rel_dir(old_id, claimed.attempt);
    let dir = r.data_dir.path().join(&rel);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("path.gcode"), b"G21\n").unwrap();
    r.queue
        .add_artifact(&lease, ArtifactKind::Gcode, rel.join("path.gcode"))
        .await
        .unwrap();
    r.queue.finish_succeeded(&lease).await.unwrap();
    assert_eq!(gcode(old_id, None).await.unwrap().status(), StatusCode::OK);
    let resp = gcode(old_id, Some("policy")).await.unwrap();
    let body = assert_problem(resp, StatusCode::NOT_FOUND, "controller").await;
    assert!(
        body["detail"]
            .as_str()
            .unwrap()
            .contains("no per-controller G-code"),
        "{body}"
    );

    // An unknown job is still the job's 404.
    let resp = gcode(old_id + 100, Some("policy")).await.unwrap();
    assert_problem(resp, StatusCode::NOT_FOUND, "id").await;

    // The parameter is in the OpenAPI document, with its pattern.
    let doc: Value = r
        .http
        .get(r.url("/api/openapi.json"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let params = doc["paths"]["/api/jobs/{id}/gcode"]["get"]["parameters"]
        .as_array()
        .unwrap();
    let controller = params
        .iter()
        .find(|p| p["name"] == "controller")
        .expect("controller parameter documented");
    assert_eq!(controller["in"], "query");
    assert_eq!(controller["required"], false);
    assert_eq!(controller["schema"]["pattern"], "^[a-z][a-z-]{0,31}$");
    r.stop().await;
}

#[tokio::test]
async fn presets_and_preview_answer_from_the_pattern_crate() {
    let r = start().await;
    let presets: Value = r
        .http
        .get(r.url("/api/presets"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let names: Vec<&str> = presets
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert!(
        names.contains(&"line") && names.contains(&"cursive"),
        "{names:?}"
    );
    let resp = r
        .http
        .post(r.url("/api/targets/preview"))
        .json(&json!({"target": {"preset": "line", "length_m": 0.05}}))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    let t: Value = resp.json().await.unwrap();
    assert!((t["length_m"].as_f64().unwrap() - 0.05).abs() < 1e-9, "{t}");
    let form = reqwest::multipart::Form::new()
        .part(
            "target",
            reqwest::multipart::Part::text(SVG).file_name("w.svg"),
        )
        .text("fit_width_m", "0.03");
    let t: Value = r
        .http
        .post(r.url("/api/targets/preview"))
        .multipart(form)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!((t["width_m"].as_f64().unwrap() - 0.03).abs() < 1e-9, "{t}");
    let resp = r
        .http
        .post(r.url("/api/targets/preview"))
        .json(&json!({"target": {"preset": "line"}, "fit": {"width_m": -1}}))
        .send()
        .await
        .unwrap();
    assert_problem(resp, StatusCode::UNPROCESSABLE_ENTITY, "fit.width_m").await;
    assert_eq!(r.stored_jobs().await, 0, "a preview stores nothing");
    r.stop().await;
}

#[tokio::test]
async fn the_preview_advises_on_printability_for_the_set_up_it_is_given() {
    let r = start().await;
    // Without a set-up: no simulation, no advice.
    let plain: Value = r
        .http
        .post(r.url("/api/targets/preview"))
        .json(&json!({"target": {"preset": "line", "length_m": 0.05}}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(plain.get("printability").is_none(), "{plain}");

    // A straight line at 1 cm/s from 7 cm: the thread lays faster than the nozzle may move.
    let resp = r
        .http
        .post(r.url("/api/targets/preview"))
        .json(&json!({
            "target": {"preset": "line", "length_m": 0.05},
            "configuration": "ribe-2006",
            "nozzle": {"height_m": 0.07, "max_speed_m_s": 0.01}
        }))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    let t: Value = resp.json().await.unwrap();
    let advice = &t["printability"];
    let laying = advice["thread"]["laying_speed_m_s"].as_f64().unwrap();
    assert!(laying > 0.01, "{advice}");
    let warning = &advice["warnings"][0];
    assert_eq!(warning["code"], "speed-below-laying-speed", "{advice}");
    assert_eq!(warning["field"], "nozzle.max_speed_m_s");
    assert!(warning["suggested_max_speed_m_s"].as_f64().unwrap() > laying);
    // The warning is also in the preview's own list, in words.
    let words = warning["message"].as_str().unwrap();
    assert!(
        t["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w.as_str() == Some(words)),
        "{t}"
    );

    // Multipart: the set-up in a `spec` part; a bad one names its field and stores nothing.
    let form = reqwest::multipart::Form::new()
        .part(
            "target",
            reqwest::multipart::Part::text(SVG).file_name("w.svg"),
        )
        .text("spec", r#"{"nozzle": {"height_m": 0.02}}"#);
    let t: Value = r
        .http
        .post(r.url("/api/targets/preview"))
        .multipart(form)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(
        (t["printability"]["height_m"].as_f64().unwrap() - 0.02).abs() < 1e-12,
        "{t}"
    );
    let form = reqwest::multipart::Form::new()
        .part(
            "target",
            reqwest::multipart::Part::text(SVG).file_name("w.svg"),
        )
        .text("spec", r#"{"nozzle": {"height_mm": 20}}"#);
    let resp = r
        .http
        .post(r.url("/api/targets/preview"))
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_problem(
        resp,
        StatusCode::UNPROCESSABLE_ENTITY,
        "spec.nozzle.height_mm",
    )
    .await;
    let resp = r
        .http
        .post(r.url("/api/targets/preview"))
        .json(&json!({"target": {"preset": "line"}, "nozzle": {"height_m": 2.0}}))
        .send()
        .await
        .unwrap();
    assert_problem(resp, StatusCode::UNPROCESSABLE_ENTITY, "nozzle.height_m").await;
    assert_eq!(r.stored_jobs().await, 0, "a preview stores nothing");
    r.stop().await;
}

#[tokio::test]
async fn openapi_health_metrics_and_frontend() {
    let r = start().await;
    let doc: Value = r
        .http
        .get(r.url("/api/openapi.json"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(doc["openapi"].as_str().unwrap().starts_with("3.1"));
    for path in [
        "/api/jobs",
        "/api/jobs/{id}",
        "/api/jobs/{id}/events",
        "/api/jobs/{id}/cancel",
        "/api/jobs/{id}/result",
        "/api/jobs/{id}/gcode",
        "/api/jobs/{id}/pattern.svg",
        "/api/jobs/{id}/policy",
        "/api/jobs/{id}/prints",
        "/api/presets",
        "/api/targets/preview",
        "/api/openapi.json",
        "/healthz",
        "/readyz",
        "/metrics",
    ] {
        assert!(
            doc["paths"][path].is_object(),
            "{path} missing from OpenAPI"
        );
    }
    for schema in [
        "JobSpec",
        "JobOut",
        "JobPage",
        "Problem",
        "TargetPreview",
        "PresetOut",
        "NozzleSpec",
        "TrainingSpec",
    ] {
        assert!(
            doc["components"]["schemas"][schema].is_object(),
            "schema {schema} missing"
        );
    }
    assert_eq!(
        r.http.get(r.url("/healthz")).send().await.unwrap().status(),
        StatusCode::OK
    );
    assert_eq!(
        r.http.get(r.url("/readyz")).send().await.unwrap().status(),
        StatusCode::OK
    );
    post_json(&r, &json!({"target": {"preset": "line"}})).await;
    let resp = r.http.get(r.url("/api/jobs/1")).send().await.unwrap();
    let rid = resp.headers()["x-request-id"].to_str().unwrap().to_string();
    assert_eq!(rid.len(), 36, "a UUID request id: {rid}");
    let text = r
        .http
        .get(r.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        text.contains("ropetrick_jobs{state=\"queued\"} 1"),
        "{text}"
    );
    assert!(
        text.contains("ropetrick_oldest_queued_job_age_seconds"),
        "{text}"
    );
    assert!(text.contains("ropetrick_http_requests_total"), "{text}");
    assert!(text.contains("route=\"/api/jobs/{id}\""), "{text}");
    assert!(
        text.contains("ropetrick_http_request_duration_seconds"),
        "{text}"
    );

    let resp = r.http.get(r.url("/")).send().await.unwrap();
    if server::frontend::embedded_files()
        .iter()
        .any(|f| f == "index.html")
    {
        assert_eq!(resp.status(), StatusCode::OK);
        assert!(
            resp.headers()[CONTENT_TYPE]
                .to_str()
                .unwrap()
                .starts_with("text/html")
        );
        for f in server::frontend::embedded_files() {
            if f.ends_with(".js") {
                let resp = r.http.get(r.url(&format!("/{f}"))).send().await.unwrap();
                assert!(
                    resp.headers()[CONTENT_TYPE]
                        .to_str()
                        .unwrap()
                        .starts_with("text/javascript"),
                    "{f}"
                );
                break;
            }
        }
    } else {
        assert_eq!(resp.status(), StatusCode::NOT_FOUND);
    }
    let resp = r.http.get(r.url("/../Cargo.toml")).send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::NOT_FOUND);
    r.stop().await;
}

/// A result.json as a worker writes it, reduced to what a study reads, for a print `offset_m`
/// off the target and `print_time_s` long.
fn study_result(offset_m: f64, print_time_s: f64) -> Value {
    let target: Vec<[f64; 2]> = (0..=100).map(|i| [i as f64 * 5e-4, 0.0]).collect();
    let deposit: Vec<[f64; 4]> = target
        .iter()
        .map(|p| [p[0], p[1] + offset_m, 0.0, 1e-4])
        .collect();
    let metrics = json!({
        "composite_score_m": 2.0 * offset_m, "mean_deviation_m": offset_m,
        "hausdorff_m": offset_m, "curvature_error": offset_m * 100.0,
        "v_star": 0.05 / print_time_s, "printed_length_m": 0.05,
        "srvf": {"arc_length_m": [0.0, 0.025, 0.05], "target_curvature_per_m": [0.0, 0.0, 0.0],
                 "printed_curvature_per_m": [1.0, 2.0, 1.0], "aligned_curvature_per_m": [1.0, 1.5, 1.0]}
    });
    json!({
        "target": {"points_m": target, "bridge": vec![false; 100]},
        "delivered": {"controller": "policy", "composite_score_m": 2.0 * offset_m},
        "policy": {"name": "policy", "deposited": deposit, "metrics": metrics, "print_time_s": print_time_s},
        "baselines": [],
    })
}

#[tokio::test]
async fn a_study_queues_one_job_per_value_aggregates_their_results_and_cancels_them() {
    let r = start().await;
    let body = json!({
        "name": "heights",
        "spec": {"target": {"preset": "line"}, "training": {"episodes": 2}},
        "vary": {"nozzle.height_m": [0.02, 0.04, 0.07]}
    });
    let resp = r
        .http
        .post(r.url("/api/studies"))
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::CREATED);
    let location = resp.headers()["location"].to_str().unwrap().to_string();
    let study: Value = resp.json().await.unwrap();
    let id = study["id"].as_i64().unwrap();
    assert_eq!(location, format!("/api/studies/{id}"));
    assert_eq!(study["state"], "queued");
    assert_eq!(study["field"], "nozzle.height_m");
    assert_eq!(study["values"], json!([0.02, 0.04, 0.07]));
    assert_eq!(study["counts"]["queued"], 3);
    let children = study["children"].as_array().unwrap();
    assert_eq!(children.len(), 3);
    for (child, h) in children.iter().zip([0.02, 0.04, 0.07]) {
        assert_eq!(child["job"]["spec"]["nozzle"]["height_m"], h);
        assert_eq!(child["job"]["study_id"], id);
        assert!(child["result"].is_null());
    }
    // The children are ordinary jobs: listed, and claimed by any worker.
    assert_eq!(r.stored_jobs().await, 3);
    let first = r.queue.claim("w1").await.unwrap().unwrap();
    assert_eq!(first.spec.nozzle.height_m, 0.02);
    let rel = jobs::artifact_rel_dir(first.id, first.attempt);
    std::fs::create_dir_all(r.data_dir.path().join(&rel)).unwrap();
    std::fs::write(
        r.data_dir.path().join(&rel).join("result.json"),
        study_result(1e-3, 10.0).to_string(),
    )
    .unwrap();
    succeed_with(
        &r,
        &first.lease(),
        &rel,
        &[(ArtifactKind::Result, "result.json")],
    )
    .await;
    let second = r.queue.claim("w2").await.unwrap().unwrap();
    let study: Value = r
        .http
        .get(r.url(&location))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(study["state"], "running");
    let done = &study["children"][0]["result"];
    assert_eq!(done["delivered"], "policy");
    assert_eq!(done["mean_deviation_m"], 1e-3);
    assert_eq!(done["height_m"], 0.02);
    assert_eq!(done["print_time_s"], 10.0);
    assert_eq!(done["curvature"]["aligned_per_m"], json!([1.0, 1.5, 1.0]));
    assert_eq!(done["deposit_m"].as_array().unwrap().len(), 101);
    assert!(study["children"][1]["result"].is_null());

    // The list shows it with its children's ids.
    let page: Value = r
        .http
        .get(r.url("/api/studies?limit=1"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(page["items"][0]["id"], id);
    assert_eq!(page["items"][0]["job_ids"].as_array().unwrap().len(), 3);
    assert!(page["next"].is_null());

    // Cancel: the queued child at once, the running one at its next heartbeat.
    let resp = r
        .http
        .post(r.url(&format!("/api/studies/{id}/cancel")))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::ACCEPTED);
    let study: Value = resp.json().await.unwrap();
    assert_eq!(study["children"][2]["job"]["state"], "cancelled");
    assert_eq!(study["children"][1]["job"]["cancel_requested"], true);
    assert!(
        r.queue
            .heartbeat(&second.lease())
            .await
            .unwrap()
            .cancel_requested
    );
    r.queue.finish_cancelled(&second.lease()).await.unwrap();
    let resp = r
        .http
        .post(r.url(&format!("/api/studies/{id}/cancel")))
        .send()
        .await
        .unwrap();
    assert_problem(resp, StatusCode::CONFLICT, "id").await;
    let study: Value = r
        .http
        .get(r.url(&location))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(study["state"], "cancelled");
    for path in ["/api/studies/999", "/api/studies/x"] {
        let resp = r.http.get(r.url(path)).send().await.unwrap();
        let problem = assert_problem(resp, StatusCode::NOT_FOUND, "id").await;
        assert_eq!(problem["type"], "/problems/study-not-found");
    }
    r.stop().await;
}

#[tokio::test]
async fn a_bad_study_is_a_problem_naming_the_field_and_stores_nothing() {
    let r = start().await;
    let spec = json!({"target": {"preset": "line"}});
    let cases = [
        (json!({"spec": spec, "vary": {}}), "vary"),
        (
            json!({"spec": spec, "vary": {"nozzle.heigth_m": [0.02, 0.03]}}),
            "vary",
        ),
        (
            json!({"spec": spec, "vary": {"target.preset": ["line", "circle"]}}),
            "vary",
        ),
        (
            json!({"spec": spec, "vary": {"nozzle.height_m": [0.02, 0.5]}}),
            "vary.nozzle.height_m[1]",
        ),
        (
            json!({"spec": spec, "vary": {"nozzle.height_m": [0.02]}}),
            "vary.nozzle.height_m",
        ),
        (
            json!({"spec": {"target": {"preset": "nope"}}, "vary": {"nozzle.height_m": [0.02, 0.03]}}),
            "spec.target.preset",
        ),
        (
            json!({"spec": {"target": {"preset": "line"}, "nozzle": {"height_m": 2}}, "vary": {"fluid.viscosity_pa_s": [5, 10]}}),
            "spec.nozzle.height_m",
        ),
        (
            json!({"spec": {"target": {"svg": SVG}}, "vary": {"fit.width_m": [0.02, 1.9]}}),
            "vary.fit.width_m[1] (fit.width_m)",
        ),
        (
            json!({"spec": spec, "vary": {"nozzle.height_m": [0.02, 0.03]}, "extra": 1}),
            "extra",
        ),
        (
            json!({"spec": spec, "vary": {"nozzle.height_m": [0.02, 0.03]}, "name": "x".repeat(201)}),
            "name",
        ),
        (json!({"vary": {"nozzle.height_m": [0.02, 0.03]}}), "(body)"),
    ];
    for (body, field) in cases {
        let resp = r
            .http
            .post(r.url("/api/studies"))
            .json(&body)
            .send()
            .await
            .unwrap();
        assert_problem(resp, StatusCode::UNPROCESSABLE_ENTITY, field).await;
    }
    assert_eq!(r.stored_jobs().await, 0);
    assert!(r.queue.studies(None, 10).await.unwrap().is_empty());

    // Multipart: a target file with the varied field as a JSON part; a missing `vary` is named.
    let form = || {
        reqwest::multipart::Form::new().part(
            "target",
            reqwest::multipart::Part::text(SVG).file_name("wave.svg"),
        )
    };
    let resp = r
        .http
        .post(r.url("/api/studies"))
        .multipart(form().text("spec", r#"{"fit": {"width_m": 0.03}}"#))
        .send()
        .await
        .unwrap();
    assert_problem(resp, StatusCode::UNPROCESSABLE_ENTITY, "vary").await;
    let resp = r
        .http
        .post(r.url("/api/studies"))
        .multipart(
            form()
                .text("spec", r#"{"fit": {"width_m": 0.03}}"#)
                .text("vary", r#"{"nozzle.max_speed_m_s": [0.02, 0.05]}"#)
                .text("name", "speeds"),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::CREATED);
    let study: Value = resp.json().await.unwrap();
    assert_eq!(study["name"], "speeds");
    assert_eq!(
        study["children"][1]["job"]["spec"]["nozzle"]["max_speed_m_s"],
        0.05
    );
    assert!(study["spec"]["target"]["svg"].is_string());

    // A retry with the same Idempotency-Key returns the first study; another request is refused.
    let body = json!({"spec": spec, "vary": {"nozzle.height_m": [0.02, 0.03]}});
    let post = |body: Value| {
        r.http
            .post(r.url("/api/studies"))
            .header("Idempotency-Key", "study-1")
            .json(&body)
            .send()
    };
    let first: Value = post(body.clone()).await.unwrap().json().await.unwrap();
    let again = post(body).await.unwrap();
    assert_eq!(again.status(), StatusCode::OK);
    assert_eq!(again.json::<Value>().await.unwrap()["id"], first["id"]);
    let other = post(json!({"spec": spec, "vary": {"nozzle.height_m": [0.02, 0.04]}}))
        .await
        .unwrap();
    assert_problem(other, StatusCode::CONFLICT, "Idempotency-Key").await;
    assert_eq!(r.stored_jobs().await, 4);
    r.stop().await;
}

/// On PostgreSQL an open event stream is woken by the event's notification: with a 2 s poll
/// (a 20 s fallback) a progress event still arrives within a fraction of a second.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sse_on_postgres_is_woken_by_the_database_not_by_polling() {
    let db = support::TestDb::postgres().await;
    let url = db.url.clone();
    let r = start_with(move |config| {
        config.database_url = Some(url);
        config.sse_poll = Duration::from_secs(2);
    })
    .await;
    let ready: Value = r
        .http
        .get(r.url("/readyz"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(
        ready,
        json!({"status": "ready", "database": "postgres", "artifact_store": "file"})
    );
    let job: Value = post_json(&r, &json!({"target": {"preset": "line"}}))
        .await
        .json()
        .await
        .unwrap();
    let id = job["id"].as_i64().unwrap();
    let mut resp = r
        .http
        .get(r.url(&format!("/api/jobs/{id}/events")))
        .send()
        .await
        .unwrap();
    let first = read_sse(&mut resp, 1).await;
    assert_eq!(first[0].2["payload"]["state"], "queued");
    let claimed = r.queue.claim("w").await.unwrap().unwrap();
    let mut latencies = Vec::new();
    for episode in 1..=5 {
        tokio::time::sleep(Duration::from_millis(50)).await;
        let written = std::time::Instant::now();
        r.queue
            .progress(
                &claimed.lease(),
                &Progress {
                    episode,
                    episodes: 5,
                    best_reward: None,
                    payload: json!({}),
                },
            )
            .await
            .unwrap();
        // The claim's state event comes first.
        let want = if episode == 1 { 2 } else { 1 };
        let got = read_sse(&mut resp, want).await;
        assert_eq!(got.last().unwrap().2["payload"]["episode"], episode);
        latencies.push(written.elapsed());
    }
    let slowest = latencies.iter().max().unwrap();
    assert!(
        *slowest < Duration::from_millis(1000),
        "events arrive by notification, not by the 2 s poll: {latencies:?}"
    );
    r.stop().await;
}

/// Another process holding SQLite's write lock past the busy timeout (a worker stopped inside
/// its transaction) is answered 503 `database-busy` with Retry-After, as problem+json naming
/// no field, not 500; nothing is stored, and once the lock goes the same request succeeds.
#[tokio::test]
async fn a_held_write_lock_is_a_503_to_retry_and_loses_nothing() {
    use sqlx::Connection;
    let r = start_with(|c| c.queue.busy_timeout = Duration::from_millis(300)).await;
    let db = r.data_dir.path().join("ropetrick.db");
    let mut holder = sqlx::SqliteConnection::connect(&format!("sqlite://{}", db.display()))
        .await
        .unwrap();
    sqlx::raw_sql("BEGIN IMMEDIATE")
        .execute(&mut holder)
        .await
        .unwrap();
    let spec = json!({"target": {"preset": "line"}, "training": {"episodes": 3}});
    let resp = post_json(&r, &spec).await;
    assert_eq!(resp.status(), StatusCode::SERVICE_UNAVAILABLE);
    assert_eq!(resp.headers()["retry-after"], "1");
    assert_eq!(
        resp.headers()[CONTENT_TYPE].to_str().unwrap(),
        "application/problem+json"
    );
    let body: Value = resp.json().await.unwrap();
    assert_eq!(body["type"], "/problems/database-busy", "{body}");
    assert_eq!(body["status"], 503);
    assert!(body.get("field").is_none(), "{body}");
    assert!(body["detail"].as_str().unwrap().contains("retry"), "{body}");
    sqlx::raw_sql("ROLLBACK")
        .execute(&mut holder)
        .await
        .unwrap();
    assert_eq!(r.stored_jobs().await, 0);
    let resp = post_json(&r, &spec).await;
    assert_eq!(resp.status(), StatusCode::CREATED);
    assert_eq!(r.stored_jobs().await, 1);
    holder.close().await.unwrap();
    r.stop().await;
}
