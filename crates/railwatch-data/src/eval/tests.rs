use super::*;
use proptest::prelude::*;
use railwatch_core::{Annotation, Category, ImageRecord};
use serde_json::Map;

fn b(x: f32, y: f32, w: f32, h: f32) -> BBox {
    BBox::new(x, y, w, h)
}

fn post(x: f32) -> BBox {
    b(x, 0.0, 10.0, 40.0)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

#[test]
fn duplicate_detections_count_once_strictly_but_all_loosely() {
    let img = ImageEval {
        gt: vec![post(0.0)],
        ignored: vec![],
        dets: vec![(post(0.0), 0.9), (post(1.0), 0.8)],
    };
    let m = evaluate(&[img], 0.5);
    assert_eq!((m.strict.tp, m.strict.fp, m.strict.fn_), (1, 1, 0));
    assert!(close(m.strict.precision, 0.5));
    assert!(close(m.strict.recall, 1.0));
    assert_eq!((m.loose.tp, m.loose.fp, m.loose.gt_hit), (2, 0, 1));
    assert!(close(m.loose.precision, 1.0));
}

#[test]
fn detections_on_ignored_boxes_are_dropped() {
    let img = ImageEval {
        gt: vec![post(0.0)],
        ignored: vec![post(100.0)],
        dets: vec![(post(100.0), 0.9), (post(200.0), 0.5)],
    };
    let m = evaluate(&[img], 0.5);
    assert_eq!((m.strict.tp, m.strict.fp, m.strict.fn_), (0, 1, 1));
    assert_eq!(m.strict.n_dropped, 1);
    assert_eq!(m.strict.n_det, 2);
    assert_eq!((m.loose.tp, m.loose.fp, m.loose.n_dropped), (0, 1, 1));
}

#[test]
fn a_detection_matching_a_counted_box_is_not_dropped_by_an_overlapping_ignored_box() {
    let img = ImageEval {
        gt: vec![post(0.0)],
        ignored: vec![post(1.0)],
        dets: vec![(post(0.0), 0.9)],
    };
    let m = evaluate(&[img], 0.5);
    assert_eq!((m.strict.tp, m.strict.n_dropped), (1, 0));
    assert_eq!(m.loose.tp, 1);
}

#[test]
fn empty_images_give_zeros() {
    let m = evaluate(&[ImageEval::default(), ImageEval::default()], 0.5);
    assert_eq!(m.n_images, 2);
    assert_eq!((m.strict.tp, m.strict.fp, m.strict.fn_), (0, 0, 0));
    assert_eq!(
        (m.strict.precision, m.strict.recall, m.strict.ap),
        (0.0, 0.0, 0.0)
    );
    assert!(m.strict.curve.is_empty());
    assert_eq!(m.loose.f1, 0.0);
    let m = evaluate(&[], 0.5);
    assert_eq!(m.n_images, 0);
}

#[test]
fn no_detections_means_every_box_is_missed() {
    let img = ImageEval {
        gt: vec![post(0.0), post(50.0)],
        ..Default::default()
    };
    let m = evaluate(&[img], 0.5);
    assert_eq!((m.strict.tp, m.strict.fn_, m.strict.n_gt), (0, 2, 2));
    assert_eq!((m.loose.fn_, m.loose.recall), (2, 0.0));
    assert_eq!(m.strict.ap, 0.0);
}

#[test]
fn no_ground_truth_makes_every_detection_false() {
    let img = ImageEval {
        dets: vec![(post(0.0), 1.0), (post(30.0), 0.5)],
        ..Default::default()
    };
    let m = evaluate(&[img], 0.5);
    assert_eq!((m.strict.fp, m.strict.recall), (2, 0.0));
    assert_eq!((m.loose.fp, m.loose.precision), (2, 0.0));
}

#[test]
fn equal_scores_match_in_input_order() {
    // Both detections overlap the one post; the first given takes it even though
    // the second overlaps it more.
    let gt = post(0.0);
    let first = post(3.0); // IoU 7/13
    let second = post(1.0); // IoU 9/11
    assert!(gt.iou(&first) >= 0.5 && gt.iou(&second) > gt.iou(&first));
    let img = ImageEval {
        gt: vec![gt],
        ignored: vec![],
        dets: vec![(first, 0.5), (second, 0.5)],
    };
    let m = evaluate(std::slice::from_ref(&img), 0.5);
    assert_eq!((m.strict.tp, m.strict.fp), (1, 1));
    // Tied scores are one point of the curve.
    assert_eq!(m.strict.curve.len(), 1);
    assert!(close(m.strict.curve[0].precision, 0.5));
    // The same detections with scores favouring the better box: still one TP.
    let mut img2 = img;
    img2.dets[1].1 = 0.6;
    let m2 = evaluate(&[img2], 0.5);
    assert_eq!((m2.strict.tp, m2.strict.fp), (1, 1));
    assert_eq!(m2.strict.curve.len(), 2);
    assert!(close(m2.strict.curve[0].precision, 1.0));
}

#[test]
fn a_detection_takes_the_best_still_unmatched_box() {
    // Two adjacent posts; the top detection sits on the first, the second
    // detection overlaps the first more but must take the second.
    let g1 = b(0.0, 0.0, 10.0, 40.0);
    let g2 = b(6.0, 0.0, 10.0, 40.0);
    let d2 = b(4.0, 0.0, 10.0, 40.0); // IoU with g1 0.6/1.4=.43; with g2 8/12=.667
    let d1 = g1;
    assert!(d2.iou(&g2) >= 0.5);
    let img = ImageEval {
        gt: vec![g1, g2],
        ignored: vec![],
        dets: vec![(d2, 0.4), (d1, 0.9)],
    };
    let m = evaluate(&[img], 0.5);
    assert_eq!((m.strict.tp, m.strict.fp, m.strict.fn_), (2, 0, 0));
}

#[test]
fn average_precision_by_hand() {
    // Scores .9 TP, .8 FP, .7 TP over 2 boxes.
    // Curve: (1, .5), (.5, .5), (2/3, 1) -> interpolated 1, 2/3, 2/3 -> AP = .5 + .5*2/3.
    let img = ImageEval {
        gt: vec![post(0.0), post(100.0)],
        ignored: vec![],
        dets: vec![(post(0.0), 0.9), (post(200.0), 0.8), (post(100.0), 0.7)],
    };
    let m = evaluate(&[img], 0.5);
    assert!(close(m.strict.ap, 0.5 + 0.5 * 2.0 / 3.0), "{}", m.strict.ap);
    let c = &m.strict.curve;
    assert_eq!(c.len(), 3);
    assert_eq!(c[1].score, 0.8);
    assert!(close(c[1].precision, 0.5) && close(c[1].recall, 0.5));
}

#[test]
fn iou_threshold_is_inclusive_and_needs_overlap() {
    let gt = b(0.0, 0.0, 10.0, 10.0);
    let det = b(0.0, 0.0, 5.0, 10.0); // IoU exactly 0.5
    let img = ImageEval {
        gt: vec![gt],
        ignored: vec![],
        dets: vec![(det, 1.0)],
    };
    assert_eq!(evaluate(std::slice::from_ref(&img), 0.5).strict.tp, 1);
    assert_eq!(evaluate(std::slice::from_ref(&img), 0.51).strict.tp, 0);
    let far = ImageEval {
        gt: vec![gt],
        ignored: vec![],
        dets: vec![(b(50.0, 0.0, 5.0, 5.0), 1.0)],
    };
    assert_eq!(
        evaluate(&[far], 0.0).strict.tp,
        0,
        "zero threshold still needs overlap"
    );
}

#[test]
fn loose_matching_counts_any_overlap() {
    let img = ImageEval {
        gt: vec![post(0.0), post(100.0)],
        ignored: vec![],
        // Barely touching the first post (IoU tiny), and exactly adjacent (no area) to the second.
        dets: vec![
            (b(9.0, 39.0, 10.0, 10.0), 1.0),
            (b(110.0, 0.0, 5.0, 5.0), 1.0),
        ],
    };
    let m = evaluate(&[img], 0.5);
    assert_eq!(
        (m.loose.tp, m.loose.fp, m.loose.gt_hit, m.loose.fn_),
        (1, 1, 1, 1)
    );
    assert_eq!(m.strict.tp, 0);
}

#[test]
fn best_threshold_by_hand() {
    // .9 TP, .8 FP, .7 TP, .6 FP over 2 boxes: F1 = .667, .5, .8, .667.
    let img = ImageEval {
        gt: vec![post(0.0), post(100.0)],
        ignored: vec![],
        dets: vec![
            (post(300.0), 0.6),
            (post(0.0), 0.9),
            (post(200.0), 0.8),
            (post(100.0), 0.7),
        ],
    };
    let (t, m) = best_threshold(&[img], 0.5);
    assert_eq!(t, 0.7);
    assert_eq!((m.strict.tp, m.strict.fp), (2, 1));
    assert!(close(m.strict.f1, 0.8));
}

#[test]
fn best_threshold_without_true_positives_keeps_nothing() {
    let img = ImageEval {
        gt: vec![post(0.0)],
        ignored: vec![],
        dets: vec![(post(300.0), 0.6), (post(200.0), 0.8)],
    };
    let (t, m) = best_threshold(&[img], 0.5);
    assert!(t > 0.8);
    assert_eq!(m.strict.tp + m.strict.fp, 0);
    let (t, _) = best_threshold(&[ImageEval::default()], 0.5);
    assert_eq!(t, f32::MAX);
}

#[test]
fn nan_scores_rank_last() {
    let img = ImageEval {
        gt: vec![post(0.0)],
        ignored: vec![],
        dets: vec![(post(0.0), f32::NAN), (post(1.0), -5.0)],
    };
    let m = evaluate(&[img], 0.5);
    // The -5 detection is taken first, so the NaN one is the duplicate.
    assert_eq!(m.strict.curve[0].score, -5.0);
    assert!(close(m.strict.curve[0].precision, 1.0));
}

fn dataset() -> Dataset {
    let mut ds = Dataset::new_posts();
    ds.categories.push(Category {
        id: 2,
        name: "crane".into(),
        supercategory: None,
        extra: Map::new(),
    });
    for id in [10, 20] {
        ds.images.push(ImageRecord {
            id,
            file_name: format!("{id}.jpg"),
            width: 640,
            height: 480,
            extra: Map::new(),
        });
    }
    let ann = |id, image_id, category_id, x, ignore| Annotation {
        id,
        image_id,
        category_id,
        bbox: post(x),
        area: None,
        iscrowd: false,
        ignore,
        extra: Map::new(),
    };
    ds.annotations = vec![
        ann(1, 10, 1, 0.0, false),
        ann(2, 10, 1, 100.0, true),
        ann(3, 20, 1, 0.0, false),
        ann(4, 20, 2, 200.0, false),
    ];
    ds
}

fn res(image_id: u64, category_id: u64, x: f32, score: f32) -> CocoResult {
    CocoResult {
        image_id,
        category_id,
        bbox: post(x),
        score,
    }
}

#[test]
fn dataset_evaluation_uses_only_posts_and_honours_ignore() {
    let ds = dataset();
    let dets = [
        res(10, 1, 0.0, 0.9),   // TP
        res(10, 1, 100.0, 0.9), // on the ignored post: dropped
        res(20, 1, 200.0, 0.5), // on the crane: FP for posts
        res(20, 2, 0.0, 0.5),   // crane detection: not evaluated
    ];
    let m = evaluate_dataset(&ds, &dets, 0.5).unwrap();
    assert_eq!(m.n_images, 2);
    assert_eq!((m.strict.tp, m.strict.fp, m.strict.fn_), (1, 1, 1));
    assert_eq!((m.strict.n_det, m.strict.n_dropped), (3, 1));
}

#[test]
fn dataset_evaluation_names_unknown_images() {
    let ds = dataset();
    let dets = [
        res(10, 1, 0.0, 0.9),
        res(99, 1, 0.0, 0.9),
        res(99, 1, 5.0, 0.9),
    ];
    let e = evaluate_dataset(&ds, &dets, 0.5).unwrap_err();
    match &e {
        DataError::UnknownImages { count, ids } => {
            assert_eq!(*count, 2);
            assert_eq!(ids, &vec![99]);
        }
        other => panic!("wrong error: {other}"),
    }
    assert!(e.to_string().contains("99"));
    let mut no_posts = ds;
    no_posts.categories.retain(|c| c.id != 1);
    assert!(matches!(
        evaluate_dataset(&no_posts, &[], 0.5),
        Err(DataError::NoPostCategory { .. })
    ));
}

#[test]
fn missing_posts_match_within_one_post_height() {
    let gt = [b(100.0, 50.0, 8.0, 30.0), b(200.0, 50.0, 8.0, 30.0)];
    // 29 px right of the first: hit; 31 px right of the second: miss.
    let pred = [b(129.0, 50.0, 8.0, 30.0), b(231.0, 50.0, 8.0, 30.0)];
    let m = match_points(&pred, &gt);
    assert_eq!((m.tp, m.fp, m.fn_), (1, 1, 1));
    assert!(close(m.precision, 0.5) && close(m.recall, 0.5));
}

#[test]
fn missing_posts_match_one_to_one_closest_first() {
    let gt = [b(100.0, 50.0, 8.0, 30.0), b(120.0, 50.0, 8.0, 30.0)];
    // p0 is 5 from g0 and 15 from g1; p1 is 2 from g0 and 22 from g1.
    let pred = [b(105.0, 50.0, 8.0, 30.0), b(98.0, 50.0, 8.0, 30.0)];
    let m = match_points(&pred, &gt);
    assert_eq!((m.tp, m.fp, m.fn_), (2, 0, 0));
    // Pooling two images sums the counts.
    let none = match_points(&[], &gt);
    let pooled: PointMatch = [m, none].into_iter().sum();
    assert_eq!((pooled.tp, pooled.fn_), (2, 2));
    assert!(close(pooled.recall, 0.5));
    assert_eq!(match_points(&[], &[]), PointMatch::default());
}

fn arb_box() -> impl Strategy<Value = BBox> {
    (0f32..200.0, 0f32..100.0, 1f32..30.0, 1f32..60.0).prop_map(|(x, y, w, h)| b(x, y, w, h))
}

fn arb_image() -> impl Strategy<Value = ImageEval> {
    (
        prop::collection::vec(arb_box(), 0..6),
        prop::collection::vec(arb_box(), 0..2),
        // Scores from a small set, so ties happen.
        prop::collection::vec((arb_box(), (0u8..6).prop_map(|s| f32::from(s) / 5.0)), 0..8),
    )
        .prop_map(|(gt, ignored, dets)| ImageEval { gt, ignored, dets })
}

fn arb_images() -> impl Strategy<Value = Vec<ImageEval>> {
    prop::collection::vec(arb_image(), 0..4)
}

fn in_unit(x: f64) -> bool {
    (0.0..=1.0).contains(&x)
}

proptest! {
    #[test]
    fn metrics_are_bounded_and_consistent(images in arb_images(), iou in 0.1f32..0.9) {
        let m = evaluate(&images, iou);
        let s = &m.strict;
        let l = &m.loose;
        for x in [s.precision, s.recall, s.f1, s.ap, l.precision, l.recall, l.f1] {
            prop_assert!(in_unit(x));
        }
        prop_assert_eq!(s.tp + s.fn_, s.n_gt);
        prop_assert_eq!(s.tp + s.fp + s.n_dropped, s.n_det);
        prop_assert_eq!(l.tp + l.fp + l.n_dropped, l.n_det);
        prop_assert_eq!(l.gt_hit + l.fn_, l.n_gt);
        // Every strict match is a distinct box with positive overlap, so also hit loosely.
        prop_assert!(s.tp <= l.gt_hit);
        prop_assert!(s.ap <= 1.0);
        // The curve's recall never decreases as the threshold falls.
        for w in s.curve.windows(2) {
            prop_assert!(w[0].score > w[1].score);
            prop_assert!(w[0].recall <= w[1].recall);
        }
    }

    #[test]
    fn a_far_away_detection_never_raises_precision(images in arb_images(), score in 0f32..1.0) {
        prop_assume!(!images.is_empty());
        let before = evaluate(&images, 0.5);
        let mut more = images.clone();
        more[0].dets.push((b(10_000.0, 10_000.0, 10.0, 10.0), score));
        let after = evaluate(&more, 0.5);
        prop_assert!(after.strict.precision <= before.strict.precision);
        prop_assert!(after.loose.precision <= before.loose.precision);
        prop_assert_eq!(after.strict.recall, before.strict.recall);
        prop_assert_eq!(after.strict.fp, before.strict.fp + 1);
    }

    #[test]
    fn best_threshold_matches_brute_force(images in arb_images()) {
        let (t, m) = best_threshold(&images, 0.5);
        let mut scores: Vec<f32> = images.iter().flat_map(|i| i.dets.iter().map(|d| d.1)).collect();
        scores.sort_by(f32::total_cmp);
        scores.dedup();
        let mut best = 0.0f64;
        for &s in &scores {
            let kept: Vec<ImageEval> = images.iter().map(|i| ImageEval {
                gt: i.gt.clone(),
                ignored: i.ignored.clone(),
                dets: i.dets.iter().copied().filter(|d| d.1 >= s).collect(),
            }).collect();
            best = best.max(evaluate(&kept, 0.5).strict.f1);
        }
        prop_assert!((m.strict.f1 - best).abs() < 1e-9, "fast {} brute {}", m.strict.f1, best);
        let all = evaluate(&images, 0.5);
        prop_assert!(m.strict.f1 >= all.strict.f1 - 1e-12);
        let kept_all = images.iter().flat_map(|i| &i.dets).filter(|d| d.1 >= t).count();
        prop_assert_eq!(kept_all, m.strict.n_det);
    }

    #[test]
    fn detection_order_does_not_matter_for_distinct_scores(img in arb_image(), seed in 0usize..100) {
        let mut shuffled = img.clone();
        // Make scores distinct, then rotate the list.
        for (i, d) in shuffled.dets.iter_mut().enumerate() {
            d.1 = i as f32;
        }
        let base = shuffled.clone();
        let n = shuffled.dets.len().max(1);
        shuffled.dets.rotate_left(seed % n);
        prop_assert_eq!(evaluate(&[base], 0.5), evaluate(&[shuffled], 0.5));
    }

    #[test]
    fn point_match_counts_add_up(pred in prop::collection::vec(arb_box(), 0..6), gt in prop::collection::vec(arb_box(), 0..6)) {
        let m = match_points(&pred, &gt);
        prop_assert_eq!(m.tp + m.fp, pred.len());
        prop_assert_eq!(m.tp + m.fn_, gt.len());
        prop_assert!(in_unit(m.precision) && in_unit(m.recall) && in_unit(m.f1));
    }
}

#[test]
fn next_above_is_the_next_float() {
    for s in [0.0f32, -0.0, 1.0, -1.0, 1e-30, -1e-30, 12345.678] {
        let n = next_above(s);
        assert!(n > s, "{s}");
        // Nothing lies strictly between.
        let mid = ((f64::from(s) + f64::from(n)) / 2.0) as f32;
        assert!(mid == s || mid == n, "{s} -> {n}");
    }
    assert_eq!(next_above(f32::MAX), f32::MAX);
}

#[test]
fn edges_are_matched_by_length_within_the_tolerance() {
    use railwatch_core::Point;
    let seg = |x0: f32, y0: f32, x1: f32, y1: f32| [Point::new(x0, y0), Point::new(x1, y1)];
    let truth = [
        seg(100.0, 200.0, 500.0, 200.0),
        seg(0.0, 600.0, 100.0, 600.0),
    ];
    // On the first span but 6 px off and overhanging it by 100 px; nothing on the second.
    let pred = [seg(300.0, 206.0, 600.0, 206.0)];
    let m = match_segments(&pred, &truth, 8.0);
    assert!((m.predicted_px - 300.0).abs() < 1e-3 && (m.truth_px - 500.0).abs() < 1e-3);
    // 200 of the 300 px lie on the span (the tolerance reaches ~8 px past its end).
    assert!((m.precision() - 0.68).abs() < 0.03, "{m:?}");
    assert!((m.recall() - 0.41).abs() < 0.03, "{m:?}");
    // Out of tolerance: nothing matches.
    let far = match_segments(&[seg(100.0, 220.0, 500.0, 220.0)], &truth, 8.0);
    assert_eq!((far.precision(), far.recall()), (0.0, 0.0));
    // Pooled over images.
    let mut total = m;
    total += far;
    assert!((total.predicted_px - 700.0).abs() < 1e-3 && (total.truth_px - 1000.0).abs() < 1e-3);
    assert_eq!(match_segments(&[], &[], 8.0).precision(), 0.0);
}

#[test]
fn edges_on_dont_care_spans_are_neither_right_nor_wrong() {
    use railwatch_core::Point;
    let seg = |x0: f32, y0: f32, x1: f32, y1: f32| [Point::new(x0, y0), Point::new(x1, y1)];
    let truth = [seg(0.0, 100.0, 200.0, 100.0)];
    let dont_care = [seg(0.0, 300.0, 200.0, 300.0)];
    let pred = [seg(0.0, 100.0, 200.0, 100.0), seg(0.0, 300.0, 200.0, 300.0)];
    let plain = match_segments(&pred, &truth, 5.0);
    let with = match_segments_with(&pred, &truth, &dont_care, 5.0);
    assert!((plain.precision() - 0.5).abs() < 0.01, "{plain:?}");
    assert!((with.precision() - 1.0).abs() < 1e-9, "{with:?}");
    assert_eq!(with.recall(), plain.recall());
    // A prediction elsewhere is still wrong.
    let off = match_segments_with(&[seg(0.0, 500.0, 200.0, 500.0)], &truth, &dont_care, 5.0);
    assert_eq!(off.precision(), 0.0);
}
