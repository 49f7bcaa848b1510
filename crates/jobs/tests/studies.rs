//! Studies on real databases (every test on SQLite and on PostgreSQL, `support::TestDb`): a study and its children are stored together, the children
//! are ordinary jobs any worker claims, the study's state follows its children's, cancelling
//! cascades, and an idempotent retry returns the first study.

#[macro_use]
mod support;

use jobs::{JobState, NewStudy, QueueError, QueueOptions, StudyRequest};
use serde_json::{Value, json};
use support::TestDb;

fn request(values: Value) -> StudyRequest {
    StudyRequest {
        name: Some("heights".into()),
        spec: json!({"target": {"preset": "line"}, "training": {"episodes": 2, "seed": 7}}),
        vary: json!({ "nozzle.height_m": values })
            .as_object()
            .cloned()
            .unwrap(),
    }
}

fn new_study(values: Value, key: Option<&str>) -> NewStudy {
    let plan = request(values).plan().unwrap();
    NewStudy {
        name: plan.name,
        field: plan.field,
        base: plan.base,
        children: plan.values.into_iter().zip(plan.children).collect(),
        idempotency_key: key.map(str::to_string),
    }
}

async fn a_study_enqueues_one_job_per_value_that_workers_claim(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    let created = q
        .create_study(new_study(json!([0.02, 0.04, 0.07]), None))
        .await
        .unwrap();
    assert!(created.created);
    let study = q.study(created.id).await.unwrap().expect("stored");
    assert_eq!(study.field, "nozzle.height_m");
    assert_eq!(study.name.as_deref(), Some("heights"));
    assert_eq!(study.state(), JobState::Queued);
    let values: Vec<Value> = study.children.iter().map(|c| c.value.clone()).collect();
    assert_eq!(values, vec![json!(0.02), json!(0.04), json!(0.07)]);
    for child in &study.children {
        assert_eq!(child.job.study_id, Some(created.id));
        assert_eq!(child.job.spec["nozzle"]["height_m"], child.value);
        assert_eq!(child.job.spec["training"]["seed"], 7);
    }
    // Two workers take the children like any jobs, oldest first.
    let a = q.claim("w1").await.unwrap().unwrap();
    let b = q.claim("w2").await.unwrap().unwrap();
    assert_eq!(
        (a.id, b.id),
        (study.children[0].job.id, study.children[1].job.id)
    );
    assert_eq!(a.spec.nozzle.height_m, 0.02);
    q.finish_succeeded(&a.lease()).await.unwrap();
    let study = q.study(created.id).await.unwrap().unwrap();
    assert_eq!(study.state(), JobState::Running);
    let counts: Vec<(JobState, usize)> = study.counts();
    assert_eq!(
        counts,
        vec![
            (JobState::Queued, 1),
            (JobState::Running, 1),
            (JobState::Succeeded, 1),
            (JobState::Failed, 0),
            (JobState::Cancelled, 0)
        ]
    );
    // A job outside any study says so.
    let lone = q
        .enqueue(
            jobs::JobSpec::from_value(json!({"target": {"preset": "line"}})).unwrap(),
            Default::default(),
        )
        .await
        .unwrap();
    assert_eq!(q.get(lone.id).await.unwrap().unwrap().study_id, None);
    assert!(q.study(created.id + 1).await.unwrap().is_none());
}

async fn cancelling_a_study_cancels_queued_children_and_stops_running_ones(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    let id = q
        .create_study(new_study(json!([0.02, 0.04, 0.07]), None))
        .await
        .unwrap()
        .id;
    let running = q.claim("w1").await.unwrap().unwrap();
    let done = q.claim("w2").await.unwrap().unwrap();
    q.finish_succeeded(&done.lease()).await.unwrap();

    let c = q.cancel_study(id).await.unwrap();
    assert_eq!((c.cancelled, c.stopping), (1, 1));
    let study = q.study(id).await.unwrap().unwrap();
    assert!(study.cancel_requested);
    let states: Vec<JobState> = study.children.iter().map(|c| c.job.state).collect();
    assert_eq!(
        states,
        vec![JobState::Running, JobState::Succeeded, JobState::Cancelled]
    );
    assert!(study.children[0].job.cancel_requested);
    // The worker sees the flag at its next heartbeat and stops.
    assert!(
        q.heartbeat(&running.lease())
            .await
            .unwrap()
            .cancel_requested
    );
    q.finish_cancelled(&running.lease()).await.unwrap();
    let study = q.study(id).await.unwrap().unwrap();
    assert_eq!(study.state(), JobState::Cancelled);
    assert!(
        q.claim("w3").await.unwrap().is_none(),
        "nothing left to run"
    );
    // Nothing is left to cancel now.
    assert!(matches!(
        q.cancel_study(id).await,
        Err(QueueError::StudyFinished(i)) if i == id
    ));
    assert!(matches!(
        q.cancel_study(id + 100).await,
        Err(QueueError::StudyNotFound(_))
    ));
}

async fn an_idempotent_retry_returns_the_first_study_and_a_different_one_is_refused(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    let first = q
        .create_study(new_study(json!([0.02, 0.04]), Some("k1")))
        .await
        .unwrap();
    let again = q
        .create_study(new_study(json!([0.02, 0.04]), Some("k1")))
        .await
        .unwrap();
    assert_eq!(again.id, first.id);
    assert!(!again.created);
    let other = q
        .create_study(new_study(json!([0.02, 0.05]), Some("k1")))
        .await;
    assert!(matches!(
        other,
        Err(QueueError::StudyIdempotencyConflict { existing_id, .. }) if existing_id == first.id
    ));
    // Only the first study's two jobs exist.
    let all = q
        .list(&jobs::ListQuery {
            state: None,
            before_id: None,
            limit: 100,
        })
        .await
        .unwrap();
    assert_eq!(all.len(), 2);
}

async fn studies_page_newest_first(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    let mut ids = Vec::new();
    for top in [0.03, 0.04, 0.05] {
        ids.push(
            q.create_study(new_study(json!([0.02, top]), None))
                .await
                .unwrap()
                .id,
        );
    }
    let page = q.studies(None, 2).await.unwrap();
    assert_eq!(
        page.iter().map(|s| s.id).collect::<Vec<_>>(),
        vec![ids[2], ids[1]]
    );
    assert_eq!(page[0].children.len(), 2);
    let rest = q.studies(Some(ids[1]), 2).await.unwrap();
    assert_eq!(rest.iter().map(|s| s.id).collect::<Vec<_>>(), vec![ids[0]]);
}

on_both_backends!(
    a_study_enqueues_one_job_per_value_that_workers_claim,
    cancelling_a_study_cancels_queued_children_and_stops_running_ones,
    an_idempotent_retry_returns_the_first_study_and_a_different_one_is_refused,
    studies_page_newest_first,
);
