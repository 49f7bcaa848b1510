//! The artifact store against a real S3-compatible server (moto, `scripts/s3-throwaway`):
//! files and directories round-trip, uploads are create-only, listings see only their prefix,
//! and a missing bucket or an unreachable server fails the start-up check.

mod support;

use bytes::Bytes;
use jobs::{ArtifactStore, StoreError, StoreUrl};
use std::path::Path;

fn store() -> ArtifactStore {
    ArtifactStore::open_with(&support::s3_store_url(), &support::s3_settings())
        .expect("opening the test bucket")
}

#[tokio::test]
async fn s3_round_trips_files_and_directories_and_puts_are_create_only() {
    let store = store();
    store.check().await.expect("the test bucket answers");
    let result = Path::new("artifacts/3/1/result.json");
    store
        .put(result, Bytes::from_static(b"{\"a\":1}"))
        .await
        .unwrap();
    // A second put of the key (a zombie, or a retry) leaves the first object.
    store
        .put(result, Bytes::from_static(b"{\"b\":2}"))
        .await
        .unwrap();
    assert_eq!(
        store.read(result).await.unwrap(),
        Bytes::from_static(b"{\"a\":1}")
    );

    let local = tempfile::tempdir().unwrap();
    let ckpt = local.path().join("checkpoint");
    std::fs::create_dir_all(ckpt.join("nested")).unwrap();
    std::fs::write(ckpt.join("weights.safetensors"), vec![7u8; 200_000]).unwrap();
    std::fs::write(ckpt.join("nested/state.json"), b"{}").unwrap();
    let key = Path::new("artifacts/3/1/checkpoint/12-345");
    store.upload(key, &ckpt).await.unwrap();
    assert_eq!(
        store.list(key).await.unwrap(),
        vec![
            ("nested/state.json".into(), 2),
            ("weights.safetensors".into(), 200_000)
        ]
    );
    // The listing of a directory is not fooled by a sibling sharing its name's start.
    store
        .put(
            Path::new("artifacts/3/1/checkpoint/12-3456/x"),
            Bytes::from_static(b"x"),
        )
        .await
        .unwrap();
    assert_eq!(store.list(key).await.unwrap().len(), 2);

    let back = tempfile::tempdir().unwrap();
    assert_eq!(store.download_dir(key, back.path()).await.unwrap(), 2);
    assert_eq!(
        std::fs::read(back.path().join("weights.safetensors")).unwrap(),
        vec![7u8; 200_000]
    );
    assert!(matches!(
        store.read(Path::new("artifacts/3/2/result.json")).await,
        Err(StoreError::NotFound { .. })
    ));
}

#[tokio::test]
async fn a_missing_bucket_or_an_unreachable_server_fails_the_check() {
    let missing = StoreUrl::S3 {
        bucket: "no-such-bucket-here".into(),
        prefix: String::new(),
    };
    let store = ArtifactStore::open_with(&missing, &support::s3_settings()).unwrap();
    let error = store.check().await.expect_err("no such bucket");
    assert!(matches!(error, StoreError::Store(_)), "{error}");

    let mut settings = support::s3_settings();
    // A port nothing listens on (bound and dropped).
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    settings[0].1 = format!("http://127.0.0.1:{port}");
    let unreachable = ArtifactStore::open_with(&support::s3_store_url(), &settings);
    match unreachable {
        Ok(store) => assert!(store.check().await.is_err()),
        Err(error) => panic!("opening needs no request: {error}"),
    }
}
