//! Checkpoint and resume: N episodes, a checkpoint, then M more give exactly what N + M episodes
//! straight give (returns bit for bit), for the MLP and the LSTM, acting in one thread or on the
//! collector thread.

use trainer::{EnvConfig, NetworkKind, TrainConfig, TrainError, Trainer, VracerConfig};

fn config(network: NetworkKind) -> TrainConfig {
    let mut env = EnvConfig::straight_line(0.012, 0.05).unwrap();
    env.lead_in_speed_m_s = Some(0.035);
    TrainConfig {
        env,
        learner: VracerConfig {
            batch_size: 16,
            buffer_min_steps: 60,
            buffer_max_steps: 150,
            hidden_sizes: vec![16, 16],
            lstm_units: 8,
            bptt_window: 4,
            refresh_every_steps: 50,
            learning_rate: 1e-3,
            ..VracerConfig::default()
        },
        network,
        episodes: 6,
        seed: 42,
        eval_every: 2,
        torch_threads: Some(1),
        follow_speed_m_s: 0.005,
        algorithm: trainer::Algorithm::Vracer,
        action: trainer::ActionKind::Absolute,
        base: trainer::BaseKind::FollowTangent,
        refine: trainer::RefineConfig::default(),
        residual: trainer::ResidualConfig::default(),
        init: trainer::InitKind::Scratch,
        base_lag_turns: Vec::new(),
        mirror_averaged_policy: false,
        fine_tune_critic_first: None,
    }
}

fn returns(t: &Trainer) -> Vec<(u64, u64)> {
    t.reward_curve()
        .iter()
        .map(|r| {
            (
                r.episode_return.to_bits(),
                r.eval_return.unwrap_or(0.0).to_bits(),
            )
        })
        .collect()
}

#[test]
fn n_plus_checkpoint_plus_m_equals_n_plus_m() {
    let cases = [
        (NetworkKind::Mlp, false),
        (NetworkKind::Lstm, false),
        (NetworkKind::Mlp, true),
        (NetworkKind::Lstm, true),
    ];
    for (network, collector_thread) in cases {
        let mut cfg = config(network);
        cfg.learner.collector_thread = collector_thread;
        let mut straight = Trainer::new(cfg.clone()).unwrap();
        for _ in 0..6 {
            straight.run_episode().unwrap();
        }
        assert!(
            straight.learner().grad_steps() > 50,
            "training happened and crossed a refresh"
        );

        let dir = tempfile::tempdir().unwrap();
        let ckpt = dir.path().join("checkpoint");
        let mut first = Trainer::new(cfg.clone()).unwrap();
        for _ in 0..3 {
            first.run_episode().unwrap();
        }
        first.save_checkpoint(&ckpt).unwrap();
        // a second save replaces the first atomically
        first.save_checkpoint(&ckpt).unwrap();
        drop(first);
        let mut resumed = Trainer::load_checkpoint(cfg.clone(), &ckpt).unwrap();
        assert_eq!(resumed.episodes_done(), 3);
        for _ in 0..3 {
            resumed.run_episode().unwrap();
        }
        assert_eq!(
            returns(&straight),
            returns(&resumed),
            "{network:?}, collector thread {collector_thread}"
        );
        assert_eq!(
            straight.learner().grad_steps(),
            resumed.learner().grad_steps()
        );
        assert_eq!(
            straight.learner().beta().to_bits(),
            resumed.learner().beta().to_bits()
        );
        let a = straight.finish().unwrap();
        let b = resumed.finish().unwrap();
        assert_eq!(
            a.policy.episode_return.to_bits(),
            b.policy.episode_return.to_bits()
        );
        assert_eq!(a.best_episode, b.best_episode);
        assert_eq!(a.baselines.len(), 3);
        assert_eq!(a.baselines[0].name, "follow");
        assert_eq!(a.baselines[1].name, "follow-lagged");
        assert_eq!(a.baselines[2].name, "follow-tangent");
        // the outcome round-trips through JSON
        let json = serde_json::to_string(&a).unwrap();
        let back: trainer::TrainOutcome = serde_json::from_str(&json).unwrap();
        assert_eq!(back.episodes_done, 6);
    }
}

#[test]
fn a_checkpoint_refuses_a_different_configuration() {
    let cfg = config(NetworkKind::Mlp);
    let trainer = Trainer::new(cfg.clone()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    trainer.save_checkpoint(dir.path()).unwrap();
    let other = TrainConfig {
        seed: 43,
        ..cfg.clone()
    };
    match Trainer::load_checkpoint(other, dir.path()) {
        Err(TrainError::Checkpoint { message, .. }) => {
            assert!(message.contains("seed"), "{message}")
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("accepted a different seed"),
    }
    // more episodes is fine
    let longer = TrainConfig {
        episodes: 100,
        ..cfg
    };
    assert!(Trainer::load_checkpoint(longer, dir.path()).is_ok());
    // a missing directory is a clear error
    assert!(matches!(
        Trainer::load_checkpoint(config(NetworkKind::Mlp), &dir.path().join("nope")),
        Err(TrainError::Checkpoint { .. })
    ));
}
