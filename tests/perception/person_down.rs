//! The person who stays down (`perception::down`) on synthetic poses,
//! through the pipeline the daemon runs: a roll off the bed, a slow slide
//! to the floor, lying in bed for an hour, a person found lying where
//! people stood, and a camera that turns meanwhile. Each of the falls here
//! is one today's motion rule does not ask about: too slow, or from lying.

use nuni::cue::Cue;
use nuni::perception::classifier::RuleClassifier;
use nuni::perception::down::Floor;
use nuni::perception::pipeline::{Observed, Pipeline, Settings};
use nuni::perception::pose::{Person, PoseFrame};

const FPS: f64 = 15.0;
const W: u32 = 640;
const H: u32 = 360;

/// A standing person's joints as (x, y) in their heights from the feet
/// (COCO order): y up is negative.
const STANDING: [(f32, f32); 17] = [
    (0.0, -0.94),
    (-0.02, -0.95),
    (0.02, -0.95),
    (-0.04, -0.94),
    (0.04, -0.94),
    (-0.1, -0.8),
    (0.1, -0.8),
    (-0.12, -0.65),
    (0.12, -0.65),
    (-0.12, -0.53),
    (0.12, -0.53),
    (-0.07, -0.48),
    (0.07, -0.48),
    (-0.07, -0.26),
    (0.07, -0.26),
    (-0.07, -0.04),
    (0.07, -0.04),
];

/// Sitting on the floor, legs out to the right, back upright.
const ON_THE_FLOOR: [(f32, f32); 17] = [
    (0.0, -0.47),
    (-0.02, -0.48),
    (0.02, -0.48),
    (-0.04, -0.47),
    (0.04, -0.47),
    (-0.08, -0.34),
    (0.08, -0.34),
    (-0.1, -0.2),
    (0.1, -0.2),
    (0.05, -0.1),
    (0.12, -0.1),
    (-0.05, -0.04),
    (0.05, -0.04),
    (0.25, -0.06),
    (0.27, -0.06),
    (0.45, -0.03),
    (0.47, -0.03),
];

/// A person `h` pixels tall with joints `pts`, feet at (`x`, `y`), turned
/// `deg` degrees about the feet (90: lying, head to the left).
fn person(pts: &[(f32, f32); 17], x: f32, y: f32, h: f32, deg: f32) -> Person {
    let (s, c) = (deg.to_radians().sin(), deg.to_radians().cos());
    let k: Vec<[f32; 3]> = pts
        .iter()
        .map(|&(px, py)| {
            let (dx, dy) = (px * h, py * h);
            [x + dx * c + dy * s, y - dx * s + dy * c, 0.9]
        })
        .collect();
    let fold = |f: fn(f32, f32) -> f32, i: usize, init: f32| k.iter().map(|p| p[i]).fold(init, f);
    let pad = 0.04 * h;
    Person {
        bbox: [
            fold(f32::min, 0, f32::MAX) - pad,
            fold(f32::min, 1, f32::MAX) - pad,
            fold(f32::max, 0, f32::MIN) + pad,
            fold(f32::max, 1, f32::MIN) + pad,
        ],
        score: 0.9,
        keypoints: k,
    }
}

fn blend(a: &[(f32, f32); 17], b: &[(f32, f32); 17], p: f32) -> [(f32, f32); 17] {
    std::array::from_fn(|i| {
        (
            a[i].0 + (b[i].0 - a[i].0) * p,
            a[i].1 + (b[i].1 - a[i].1) * p,
        )
    })
}

/// 0 before `from`, 1 after `from + over`, linear between.
fn ease(t: f64, from: f64, over: f64) -> f32 {
    ((t - from) / over).clamp(0.0, 1.0) as f32
}

/// A small deterministic wobble, as real detections have.
fn wobble(mut p: Person, t: f64, amp: f32) -> Person {
    for (i, k) in p.keypoints.iter_mut().enumerate() {
        let ph = t * 5.1 + i as f64 * 1.3;
        k[0] += amp * ph.sin() as f32;
        k[1] += amp * (ph * 1.7).cos() as f32;
    }
    let d = amp * (t * 3.3).sin() as f32;
    p.bbox = [p.bbox[0] + d, p.bbox[1] - d, p.bbox[2] - d, p.bbox[3] + d];
    p
}

/// `secs` of frames from `scene(t)` (everyone in view, where the camera
/// points) through `pl`; the possible_collapse cues' times.
fn run(
    pl: &mut Pipeline,
    from: f64,
    secs: f64,
    scene: impl Fn(f64) -> (Vec<Person>, Option<[f64; 2]>),
) -> Vec<f64> {
    let mut out = Vec::new();
    for i in 0..(secs * FPS) as usize {
        let t = from + i as f64 / FPS;
        let (persons, camera) = scene(t);
        let f = PoseFrame {
            t,
            width: W,
            height: H,
            persons,
            camera,
        };
        for o in pl.push(&f).unwrap() {
            if let Observed::Cue { t, cue, .. } = o {
                assert_eq!(
                    cue,
                    Cue::PossibleCollapse,
                    "only the person down is asked about"
                );
                out.push(t);
            }
        }
    }
    out
}

fn pipeline() -> Pipeline {
    Pipeline::new(Settings::default(), Box::new(RuleClassifier::default()))
}

const DOWN_S: f64 = 4.0;

#[test]
fn a_roll_off_the_bed_onto_the_floor_is_asked_about_once_they_stay_there() {
    // Lying on the bed (nobody has stood in view), rolls over its edge at
    // 10 s and lies on the floor beside it, 0.4 body lengths lower.
    let cues = run(&mut pipeline(), 0.0, 40.0, |t| {
        let p = ease(t, 10.0, 0.7);
        let (x, y) = (420.0 + 20.0 * p, 150.0 + 100.0 * p);
        (
            vec![wobble(person(&STANDING, x, y, 250.0, 90.0), t, 1.0)],
            None,
        )
    });
    assert_eq!(cues.len(), 1, "{cues:?}");
    let rest = 10.7;
    assert!(
        cues[0] >= rest + DOWN_S - 0.5 && cues[0] <= rest + 10.0,
        "{cues:?}"
    );
}

#[test]
fn a_slow_slide_down_to_the_floor_is_asked_about() {
    // Stands for 3 s, then takes 6 s to come down to sitting on the floor
    // with the legs out (too slow for the fall rule), and stays there.
    let cues = run(&mut pipeline(), 0.0, 30.0, |t| {
        let pose = blend(&STANDING, &ON_THE_FLOOR, ease(t, 3.0, 6.0));
        (
            vec![wobble(person(&pose, 300.0, 320.0, 260.0, 0.0), t, 1.0)],
            None,
        )
    });
    assert_eq!(cues.len(), 1, "{cues:?}");
    assert!(cues[0] > 9.0 && cues[0] <= 9.0 + 10.0, "{cues:?}");
}

/// Stands beside the bed (2-4 s), sits on its edge (4-7 s), lies back on it
/// and stays an hour, turning over now and then.
fn into_bed(t: f64) -> Vec<Person> {
    let bed_y = 230.0;
    if t < 4.0 {
        return vec![wobble(person(&STANDING, 300.0, 330.0, 280.0, 0.0), t, 1.0)];
    }
    if t < 7.0 {
        let seated = blend(&STANDING, &ON_THE_FLOOR, 0.6);
        return vec![wobble(person(&seated, 300.0, 330.0, 280.0, 0.0), t, 1.0)];
    }
    // On the bed: lying, its height above the floor, turning over every
    // ten minutes (the box narrows while on the side).
    let turn = ((t / 600.0).fract() < 0.02) as u8 as f32;
    let mut p = person(&STANDING, 430.0, bed_y, 270.0, 90.0 - 20.0 * turn);
    p = wobble(p, t, 1.5);
    vec![p]
}

#[test]
fn lying_in_bed_for_an_hour_after_standing_beside_it_is_never_asked_about() {
    let cues = run(&mut pipeline(), 0.0, 3600.0, |t| (into_bed(t), None));
    assert_eq!(cues, Vec::<f64>::new());
}

/// Stands at `x` for 3 s, leaves the view for 5 s (the tracker lets them
/// go), and is next seen lying on the floor there (from 8 s, 30 s).
fn found_on_the_floor(x: f32) -> impl Fn(f64) -> Vec<Person> {
    move |t| match t {
        t if t < 3.0 => vec![wobble(person(&STANDING, x, 330.0, 280.0, 0.0), t, 1.0)],
        t if t < 8.0 => vec![],
        t => vec![wobble(
            person(&STANDING, x + 130.0, 320.0, 270.0, 90.0),
            t,
            1.0,
        )],
    }
}

#[test]
fn a_person_lying_for_30_s_where_people_stood_is_asked_about_once() {
    let scene = found_on_the_floor(300.0);
    let cues = run(&mut pipeline(), 0.0, 38.0, |t| (scene(t), None));
    assert_eq!(cues.len(), 1, "{cues:?}");
    assert!(cues[0] >= 8.0 + DOWN_S && cues[0] <= 8.0 + 10.0, "{cues:?}");
}

#[test]
fn a_person_lying_where_nobody_was_seen_standing_is_not_asked_about() {
    // The same lying person with no footprint under them: nothing says it
    // is the floor (a mattress on the floor, a low bed).
    let scene = found_on_the_floor(300.0);
    let cues = run(&mut pipeline(), 0.0, 38.0, |t| {
        (if t < 8.0 { vec![] } else { scene(t) }, None)
    });
    assert_eq!(cues, Vec::<f64>::new());
}

/// The floor a pipeline learned from a person standing at `x` for 3 s.
fn learned_floor(x: f32) -> Floor {
    let mut pl = pipeline();
    run(&mut pl, 0.0, 3.0, |t| {
        (
            vec![wobble(person(&STANDING, x, 330.0, 280.0, 0.0), t, 1.0)],
            None,
        )
    });
    assert!(pl.floor().footprints().count() > 0);
    pl.floor().clone()
}

#[test]
fn a_restarted_pipeline_knows_the_floor_it_was_given() {
    let lying = |t: f64| vec![wobble(person(&STANDING, 430.0, 320.0, 270.0, 90.0), t, 1.0)];
    let fresh = run(&mut pipeline(), 0.0, 20.0, |t| (lying(t), None));
    assert_eq!(fresh, Vec::<f64>::new(), "no floor known: not asked");
    let mut restarted = pipeline().with_floor(learned_floor(300.0));
    let cues = run(&mut restarted, 0.0, 20.0, |t| (lying(t), None));
    assert_eq!(cues.len(), 1, "{cues:?}");
    assert!(cues[0] >= DOWN_S && cues[0] <= 10.0, "{cues:?}");
}

#[test]
fn the_floor_stays_where_it_is_when_the_camera_has_turned() {
    // Learned at home; then the camera has panned 20 degrees right and
    // tilted 5 down (following someone), and the person lying on the floor
    // where the footprint is shows 128 px further left and 32 px higher.
    let (pan, tilt) = (20.0, -5.0);
    let dx = (pan / 100.0 * W as f64) as f32;
    let dy = (tilt / 56.0 * H as f64) as f32;
    let lying = move |t: f64| {
        vec![wobble(
            person(&STANDING, 600.0 - dx, 320.0 + dy, 270.0, 90.0),
            t,
            1.0,
        )]
    };
    let mut turned = pipeline().with_floor(learned_floor(560.0));
    let cues = run(&mut turned, 0.0, 20.0, |t| (lying(t), Some([pan, tilt])));
    assert_eq!(cues.len(), 1, "{cues:?}");
    // Read as if the camera were at home, the same picture has the person
    // away from any footprint: the camera's pose is what found the floor.
    let mut unaware = pipeline().with_floor(learned_floor(560.0));
    let cues = run(&mut unaware, 0.0, 20.0, |t| (lying(t), None));
    assert_eq!(cues, Vec::<f64>::new());
}

#[test]
fn the_camera_sweeping_while_someone_lies_in_bed_is_no_drop() {
    // In bed an hour-like minute while the camera pans and tilts about
    // (the picture moves by up to 190 px): in the home view, nobody moved.
    let cues = run(&mut pipeline(), 0.0, 60.0, |t| {
        let pan = 30.0 * (t / 7.0).sin();
        let tilt = -15.0 * (t / 5.0).sin().abs();
        let dx = (pan / 100.0 * W as f64) as f32;
        let dy = (tilt / 56.0 * H as f64) as f32;
        let p = person(&STANDING, 430.0 - dx, 200.0 + dy, 270.0, 90.0);
        (vec![wobble(p, t, 1.0)], Some([pan, tilt]))
    });
    assert_eq!(cues, Vec::<f64>::new());
}

#[test]
fn a_visitor_standing_beside_someone_lying_marks_the_floor_under_them() {
    // Found lying from the first frame (no footprint of their own); a
    // visitor, smaller in view, stands beside them for 3 s and leaves.
    let lying = |t: f64| wobble(person(&STANDING, 430.0, 320.0, 270.0, 90.0), t, 1.0);
    let alone = run(&mut pipeline(), 0.0, 20.0, |t| (vec![lying(t)], None));
    assert_eq!(
        alone,
        Vec::<f64>::new(),
        "nobody stood: not known to be the floor"
    );
    let cues = run(&mut pipeline(), 0.0, 20.0, |t| {
        let mut v = vec![lying(t)];
        if t < 3.0 {
            v.push(wobble(person(&STANDING, 300.0, 330.0, 180.0, 0.0), t, 1.0));
        }
        (v, None)
    });
    assert_eq!(cues.len(), 1, "{cues:?}");
}

#[test]
fn a_person_whose_feet_are_out_of_the_picture_leaves_no_footprint() {
    // Standing with the feet below the frame's edge (the ankles unseen):
    // the box ends at the edge, which is not the floor.
    let mut pl = pipeline();
    run(&mut pl, 0.0, 3.0, |t| {
        let mut p = wobble(person(&STANDING, 300.0, 400.0, 420.0, 0.0), t, 1.0);
        for i in [15, 16] {
            p.keypoints[i][2] = 0.1;
        }
        p.bbox[3] = p.bbox[3].min(H as f32);
        (vec![p], None)
    });
    assert_eq!(pl.floor().footprints().count(), 0);
}

#[test]
fn a_person_who_stays_down_is_asked_about_again_every_down_repeat_s_and_not_once_they_are_up() {
    // Found on the floor at 8 s and lying there twelve minutes; then up
    // and standing for five more.
    let scene = found_on_the_floor(300.0);
    let repeat = Settings::default().down_repeat_s;
    assert_eq!(repeat, 300.0, "the documented default");
    let lying_until = 8.0 + 720.0;
    let cues = run(&mut pipeline(), 0.0, lying_until + 300.0, |t| {
        if t < lying_until {
            (scene(t), None)
        } else {
            (
                vec![wobble(person(&STANDING, 430.0, 330.0, 280.0, 0.0), t, 1.0)],
                None,
            )
        }
    });
    assert_eq!(
        cues.len(),
        3,
        "first, then at each repeat while down: {cues:?}"
    );
    for pair in cues.windows(2) {
        let gap = pair[1] - pair[0];
        assert!((gap - repeat).abs() <= 1.0 / FPS + 1e-9, "{cues:?}");
    }
    assert!(cues[2] < lying_until, "none once they are up: {cues:?}");
}

#[test]
fn the_repeat_is_in_the_streams_seconds_at_any_frame_rate() {
    // The same twelve minutes at 5 frames a second: the same times.
    let scene = found_on_the_floor(300.0);
    let mut pl = pipeline();
    let mut cues = Vec::new();
    for i in 0..(728.0 * 5.0) as usize {
        let t = i as f64 / 5.0;
        let f = PoseFrame {
            t,
            width: W,
            height: H,
            persons: scene(t),
            camera: None,
        };
        for o in pl.push(&f).unwrap() {
            if let Observed::Cue {
                t,
                cue: Cue::PossibleCollapse,
                ..
            } = o
            {
                cues.push(t);
            }
        }
    }
    assert_eq!(cues.len(), 3, "{cues:?}");
    assert!((cues[1] - cues[0] - 300.0).abs() <= 0.2 + 1e-9, "{cues:?}");
}

#[test]
fn a_person_who_gets_up_from_the_floor_is_up_once_they_have_stood_a_while() {
    // Found lying on the floor (8-38 s), then standing where they lay
    // (38-50 s), then down on the floor again.
    let scene = found_on_the_floor(300.0);
    let mut pl = pipeline();
    let mut ups = Vec::new();
    for i in 0..(60.0 * FPS) as usize {
        let t = i as f64 / FPS;
        let persons = if !(38.0..50.0).contains(&t) {
            // Lying again as they lay before they got up.
            scene(if t >= 50.0 { 37.9 } else { t })
        } else {
            vec![wobble(person(&STANDING, 430.0, 330.0, 280.0, 0.0), t, 1.0)]
        };
        let f = PoseFrame {
            t,
            width: W,
            height: H,
            persons,
            camera: None,
        };
        for o in pl.push(&f).unwrap() {
            if let Observed::Up { t, up } = o {
                ups.push((t, up));
            }
        }
    }
    // Never up in the first 3 s (not long enough); up 3 s after they
    // stood; down again once they are on the floor.
    assert_eq!(ups.len(), 2, "{ups:?}");
    assert!(ups[0].1 && (ups[0].0 - 41.0).abs() < 1e-6, "{ups:?}");
    assert!(!ups[1].1 && ups[1].0 >= 50.0 && ups[1].0 < 52.0, "{ups:?}");
}
