//! The tables print what the rows hold, in the documented units, checked cell by cell on
//! hand-made rows.

use localize::protocol::SummaryRow;
use model::metrics::Metrics;
use model::table::{Row, SeedRow, Spread};

/// The cells of the table line that starts with `first` (the text between the `┆`/`│`
/// separators, trimmed).
fn cells(text: &str, first: &str) -> Vec<String> {
    let line = text
        .lines()
        .find(|l| l.trim_start_matches('│').trim_start().starts_with(first))
        .unwrap_or_else(|| panic!("no line starting with {first:?} in\n{text}"));
    line.trim_matches('│').split('┆').map(|c| c.trim().to_owned()).collect()
}

#[test]
fn table_1_shows_each_metric_with_its_unit() {
    let row = |name: &str, top1| Row {
        name: name.into(),
        kind: "resnet18 box D=32".into(),
        metrics: Metrics { pairs: 1234, l1: 0.10449, rmse: 0.2, acc_01: 0.876 },
        top1,
        relations: None,
        predictions: None,
    };
    let text = report::metrics::rows(&[row("box", Some(0.5)), row("constant 0.5", None)]);
    assert_eq!(cells(&text, "predictor"), ["predictor", "kind", "pairs", "L1", "RMSE", "Acc<0.1", "top-1"]);
    assert_eq!(cells(&text, "box"), ["box", "resnet18 box D=32", "1234", "0.104", "0.200", "87.6%", "50.0%"]);
    // A floor cannot rank: no top-1.
    assert_eq!(cells(&text, "constant")[6], "—");
}

#[test]
fn rows_over_seeds_show_mean_and_standard_deviation() {
    let spread = |mean, sd| Some(Spread { mean, sd, runs: 3 });
    let row = SeedRow {
        name: "box".into(),
        models: vec!["a".into(), "b".into(), "c".into()],
        steps: vec![Some(3000), None, Some(2800)],
        l1: spread(0.1, 0.01),
        rmse: None,
        acc_01: spread(0.875, 0.012),
        top1: None,
        relations: None,
        zoom_in_recall: spread(0.7, 0.05),
        zoom_out_recall: None,
        zoom_in_precision: None,
        zoom_out_precision: None,
        clear_zoom_in_recall: None,
        clear_zoom_out_recall: spread(0.74, 0.02),
        scale: spread(0.056, 0.004),
    };
    let text = report::metrics::seed_rows(&[row]);
    assert!(text.starts_with("over the runs of each NAME (mean ± sample standard deviation):\n"), "{text}");
    let line = cells(&text, "box");
    assert_eq!(
        &line[..8],
        ["box", "3", "3000, ?, 2800", "0.100 ± 0.010", "–", "87.5 ± 1.2%", "–", "70.0 ± 5.0%"]
    );
    assert_eq!(&line[9..11], ["–", "74.0 ± 2.0%"]);
    assert_eq!(line[13], "0.056 ± 0.004");
    assert!(text.contains("clear: the recall over the true zooms"), "{text}");
}

#[test]
fn the_localization_summary_counts_failures_among_all_queries() {
    let row = SummaryRow {
        method: "box".into(),
        k: 3,
        candidates: 3,
        pooled: true,
        prescaled: false,
        refined: true,
        queries: 40,
        median_translation_m: Some(0.04321),
        median_rotation_deg: None,
        within_5cm_5deg: 0.575,
        failures: 2,
        seconds_retrieval: 0.00012,
        seconds_features: 0.1,
        seconds_matching: 0.2,
        seconds_pnp: 0.3,
    };
    let text = report::localization::summary(&[row]);
    let line = cells(&text, "box");
    assert_eq!(
        line,
        [
            "box", "3", "3 pooled", "no", "yes", "0.043 m", "–", "57.5%", "2 / 40", "0.0001", "0.100",
            "0.200", "0.300"
        ]
    );
    assert!(text.ends_with("failures counted as infinite errors; seconds are means per query"), "{text}");
}

#[test]
fn a_curve_point_line_shows_validation_only_where_the_run_has_it() {
    let mut point = model::train::CurvePoint {
        step: 300,
        epoch: 4,
        lr: 1e-4,
        elapsed_s: 403.2,
        train_loss: 0.033,
        train_acc: 0.527,
        val_l1: None,
        val_rmse: None,
        val_acc: None,
        val_retrieval: None,
    };
    assert_eq!(
        report::training::point(&point),
        "step    300  epoch   4  lr 1.00e-4     403 s  train loss 0.0330 acc 52.7%"
    );
    (point.val_l1, point.val_rmse, point.val_acc, point.val_retrieval) =
        (Some(0.252), Some(0.221), Some(0.44), Some(0.965));
    assert!(report::training::point(&point).ends_with("  val L1 0.252 RMSE 0.221 Acc<0.1 44.0% top-1 96.5%"));
}

#[test]
fn the_scale_of_two_images_is_undefined_where_they_share_nothing() {
    let policy = boxes::ScalePolicy::DownsampleOnly;
    // B is a 2× zoom-in of A: it sees a quarter of A, all of it seen by A.
    let zoom = report::query::pair_scale((0.25, 1.0), (100, 100), policy);
    assert_eq!(cells(&zoom, "0.250"), ["0.250", "1.000", "zoom-in", "2.000", "1.000", "0.500"]);
    let apart = report::query::pair_scale((0.0, 0.3), (100, 100), policy);
    let row = cells(&apart, "0.000");
    assert!(row[3].starts_with("undefined (") && row[4] == "–" && row[5] == "–", "{row:?}");
}

#[test]
fn true_overlaps_skip_unknown_pairs_and_a_query_the_truth_lacks() {
    let mut matrix = scenes::pairs::OverlapMatrix::new(vec!["q".into(), "a".into(), "b".into()]);
    matrix.set(0, 1, 0.4); // q→a
    matrix.set(1, 0, 0.7); // a→q
    matrix.set(0, 2, 0.1); // q→b; b→q unknown
    let truth = report::query::true_overlaps(&matrix, "q", &["a", "b"]).unwrap();
    assert_eq!(truth.len(), 1);
    assert_eq!(truth["a"], (0.4, 0.7));
    assert!(report::query::true_overlaps(&matrix, "z", &["a"]).is_none());
}
