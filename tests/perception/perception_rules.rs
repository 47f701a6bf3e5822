//! Every cue rule on synthetic keypoint sequences, positive and negative,
//! through the same pipeline the daemon runs (tracker, rules, rule
//! classifier, debounce). 15 frames a second, like the camera.

use nuni::cue::Cue;
use nuni::perception::classifier::RuleClassifier;
use nuni::perception::pipeline::{Observed, Pipeline, Settings};
use nuni::perception::pose::{Person, PoseFrame};
use nuni::perception::track::Presence;

const FPS: f64 = 15.0;
const S: f32 = 30.0; // shoulder width in pixels
const CX: f32 = 320.0;
const TOP: f32 = 20.0;

type Pts = [(f32, f32); 17];

/// An upright person facing the camera, hands hanging.
fn standing() -> Pts {
    let (c, t) = (CX, TOP);
    [
        (c, t + 0.5 * S),
        (c - 0.15 * S, t + 0.4 * S),
        (c + 0.15 * S, t + 0.4 * S),
        (c - 0.3 * S, t + 0.45 * S),
        (c + 0.3 * S, t + 0.45 * S),
        (c - 0.5 * S, t + 1.2 * S),
        (c + 0.5 * S, t + 1.2 * S),
        (c - 0.6 * S, t + 2.0 * S),
        (c + 0.6 * S, t + 2.0 * S),
        (c - 0.6 * S, t + 2.7 * S),
        (c + 0.6 * S, t + 2.7 * S),
        (c - 0.35 * S, t + 3.0 * S),
        (c + 0.35 * S, t + 3.0 * S),
        (c - 0.35 * S, t + 4.2 * S),
        (c + 0.35 * S, t + 4.2 * S),
        (c - 0.35 * S, t + 5.4 * S),
        (c + 0.35 * S, t + 5.4 * S),
    ]
}

/// The person tilted by `deg` degrees about their feet (90: lying).
fn tilted(deg: f64) -> Pts {
    let (fx, fy) = (CX, TOP + 5.4 * S);
    let (s, c) = (deg.to_radians().sin() as f32, deg.to_radians().cos() as f32);
    let mut p = standing();
    for k in &mut p {
        let (dx, dy) = (k.0 - fx, k.1 - fy);
        *k = (fx + dx * c - dy * s, fy + dx * s + dy * c);
    }
    p
}

fn lying() -> Pts {
    tilted(90.0)
}

fn person(k: &Pts) -> Person {
    let (mut x1, mut y1, mut x2, mut y2) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
    for p in k {
        x1 = x1.min(p.0);
        y1 = y1.min(p.1);
        x2 = x2.max(p.0);
        y2 = y2.max(p.1);
    }
    // A box a little larger than the joints, as a detector draws it.
    let pad = 0.3 * S;
    Person {
        bbox: [x1 - pad, y1 - pad, x2 + pad, y2 + pad],
        score: 0.9,
        keypoints: k.iter().map(|p| [p.0, p.1, 0.9]).collect(),
    }
}

/// Runs `secs` seconds of poses made by `pose(t)` and returns the cues.
fn run(secs: f64, pose: impl Fn(f64) -> Option<Pts>) -> Vec<Observed> {
    run_with(Settings::default(), secs, pose)
}

fn run_with(s: Settings, secs: f64, pose: impl Fn(f64) -> Option<Pts>) -> Vec<Observed> {
    run_people(s, secs, |t| {
        pose(t).map(|k| vec![person(&k)]).unwrap_or_default()
    })
}

/// Like `run`, with everyone in view made by `people(t)`.
fn run_people(s: Settings, secs: f64, people: impl Fn(f64) -> Vec<Person>) -> Vec<Observed> {
    let mut pl = Pipeline::new(s, Box::new(RuleClassifier::default()));
    let mut out = Vec::new();
    let frames = (secs * FPS) as usize;
    for i in 0..frames {
        let t = i as f64 / FPS;
        let persons = people(t);
        out.extend(
            pl.push(&PoseFrame {
                t,
                width: 640,
                height: 360,
                persons,
                camera: None,
            })
            .unwrap(),
        );
    }
    out
}

fn cues(obs: &[Observed]) -> Vec<(f64, Cue)> {
    obs.iter()
        .filter_map(|o| match o {
            Observed::Cue { t, cue, .. } => Some((*t, *cue)),
            _ => None,
        })
        .collect()
}

fn only(obs: &[Observed]) -> Vec<Cue> {
    cues(obs).into_iter().map(|(_, c)| c).collect()
}

/// A tiny deterministic wobble, as real keypoints have.
fn jitter(k: &mut Pts, t: f64, amp: f32) {
    for (i, p) in k.iter_mut().enumerate() {
        let ph = t * 7.3 + i as f64 * 1.7;
        p.0 += amp * (ph.sin() as f32);
        p.1 += amp * ((ph * 1.3).cos() as f32);
    }
}

#[test]
fn a_fall_from_standing_within_a_second_is_a_possible_collapse() {
    let obs = run(8.0, |t| {
        Some(tilted(90.0 * ((t - 3.0) / 0.8).clamp(0.0, 1.0)))
    });
    let c = cues(&obs);
    assert_eq!(only(&obs), [Cue::PossibleCollapse], "{c:?}");
    // Confirmed within a second of reaching the floor.
    assert!(c[0].0 > 3.0 && c[0].0 < 4.5, "{c:?}");
}

#[test]
fn lying_in_bed_for_ten_minutes_never_fires() {
    let obs = run(600.0, |t| {
        let mut k = lying();
        jitter(&mut k, t, 1.5);
        Some(k)
    });
    assert_eq!(only(&obs), []);
}

#[test]
fn lying_down_slowly_on_the_floor_is_no_fall_but_is_asked_about_once_they_stay_down() {
    // Ten seconds from standing to lying: the fall rule's window passes
    // with no cue. On the floor where they stood, though, the person who
    // stays down is asked about (by design: in a bedroom, a person on the
    // floor should be asked), perception.down_s after coming to rest.
    let obs = run(22.0, |t| {
        Some(tilted(90.0 * ((t - 2.0) / 10.0).clamp(0.0, 1.0)))
    });
    let c = cues(&obs);
    assert_eq!(only(&obs), [Cue::PossibleCollapse], "{c:?}");
    assert!(c[0].0 >= 12.0 && c[0].0 <= 12.0 + 10.0, "{c:?}");
}

fn waving(hz: f64) -> impl Fn(f64) -> Option<Pts> {
    move |t| {
        let mut k = standing();
        // Right hand up beside the head, swinging side to side.
        let swing = 0.45 * S * (2.0 * std::f64::consts::PI * hz * t).sin() as f32;
        k[8] = (CX + 1.0 * S, TOP + 1.0 * S);
        k[10] = (CX + 1.25 * S + swing, TOP + 0.5 * S);
        Some(k)
    }
}

#[test]
fn waving_at_one_to_three_hertz_is_waving() {
    for hz in [1.0, 2.0, 3.0] {
        let obs = run(4.0, waving(hz));
        let c = only(&obs);
        assert!(c.contains(&Cue::Waving), "{hz} Hz: {c:?}");
        assert!(!c.contains(&Cue::Palm), "{hz} Hz: {c:?}");
        // Once per gesture, not once per frame.
        assert_eq!(
            c.iter().filter(|&&x| x == Cue::Waving).count(),
            1,
            "{hz} Hz: {c:?}"
        );
    }
}

#[test]
fn a_palm_held_for_a_second_is_palm() {
    let obs = run(3.0, |t| {
        let mut k = standing();
        if t >= 0.5 {
            k[8] = (CX + 0.9 * S, TOP + 1.1 * S);
            k[10] = (CX + 1.1 * S, TOP + 0.55 * S);
            jitter(&mut k, t, 0.5);
        }
        Some(k)
    });
    let c = cues(&obs);
    assert_eq!(only(&obs), [Cue::Palm], "{c:?}");
    assert!(c[0].0 >= 1.4 && c[0].0 <= 2.0, "{c:?}");
}

#[test]
fn hands_at_rest_scratching_the_nose_and_drinking_fire_nothing() {
    // Resting, with natural wobble.
    let obs = run(20.0, |t| {
        let mut k = standing();
        jitter(&mut k, t, 1.0);
        Some(k)
    });
    assert_eq!(only(&obs), [], "resting");

    // Scratching the nose for 2 s, twice.
    let obs = run(10.0, |t| {
        let mut k = standing();
        if (2.0..4.0).contains(&t) || (6.0..8.0).contains(&t) {
            let rub = 0.08 * S * ((t * 25.0).sin() as f32);
            k[8] = (CX + 0.5 * S, TOP + 1.6 * S);
            k[10] = (CX + 0.05 * S + rub, TOP + 0.7 * S);
        }
        Some(k)
    });
    assert_eq!(only(&obs), [], "scratching the nose");

    // Drinking: hand to the mouth, held 4 s, and down again.
    let obs = run(10.0, |t| {
        let mut k = standing();
        let f = if t < 2.0 {
            0.0
        } else if t < 3.0 {
            (t - 2.0) as f32
        } else if t < 7.0 {
            1.0
        } else {
            (1.0 - (t - 7.0)).max(0.0) as f32
        };
        let rest = k[10];
        let mouth = (CX + 0.1 * S, TOP + 0.85 * S);
        k[10] = (
            rest.0 + (mouth.0 - rest.0) * f,
            rest.1 + (mouth.1 - rest.1) * f,
        );
        Some(k)
    });
    assert_eq!(only(&obs), [], "drinking");
}

#[test]
fn a_hand_held_to_the_chest_is_clutching_chest() {
    let obs = run(8.0, |t| {
        let mut k = standing();
        if t >= 1.0 {
            k[10] = (CX + 0.1 * S, TOP + 1.7 * S);
        }
        Some(k)
    });
    let c = cues(&obs);
    assert_eq!(only(&obs), [Cue::ClutchingChest], "{c:?}");
}

#[test]
fn a_hand_pressed_to_the_chest_through_keypoint_jitter_is_clutching_chest() {
    // Every joint a few pixels off each frame (0.08 shoulder widths), as a
    // detector's keypoints are, and the hand pressing a little.
    let obs = run(8.0, |t| {
        let mut k = standing();
        if t >= 1.0 {
            let press = 0.05 * S * (t * 3.1).sin() as f32;
            k[10] = (CX + 0.1 * S + press, TOP + 1.7 * S);
        }
        jitter(&mut k, t, 0.08 * S);
        Some(k)
    });
    let c = cues(&obs);
    assert_eq!(only(&obs), [Cue::ClutchingChest], "{c:?}");
}

#[test]
fn a_jar_carried_in_front_of_the_chest_is_not_clutching() {
    // The hand stays over the chest (within half a shoulder width of it,
    // where a clutching hand is) but never rests: lifted, turned, moved
    // from side to side, as a person holding a cup or a jar does.
    let obs = run(10.0, |t| {
        let mut k = standing();
        if t >= 1.0 {
            let (x, y) = (
                0.4 * (std::f64::consts::TAU * t / 1.9).sin() as f32,
                0.3 * (std::f64::consts::TAU * t / 1.1).sin() as f32,
            );
            k[10] = (CX + x * S, TOP + 1.74 * S + y * S);
        }
        Some(k)
    });
    assert_eq!(only(&obs), [], "{:?}", cues(&obs));
}

#[test]
fn a_hand_held_to_the_forehead_is_a_headache() {
    let obs = run(8.0, |t| {
        let mut k = standing();
        if t >= 1.0 {
            k[8] = (CX + 0.7 * S, TOP + 1.2 * S);
            k[10] = (CX + 0.2 * S, TOP + 0.3 * S);
        }
        Some(k)
    });
    assert_eq!(only(&obs), [Cue::Headache]);
}

#[test]
fn a_hand_resting_on_top_of_the_head_is_no_headache() {
    // Standing, thinking: the wrist above the forehead (0.6 shoulder
    // widths above the nose), the elbow up and out, for seven seconds.
    let obs = run(8.0, |t| {
        let mut k = standing();
        if t >= 1.0 {
            k[8] = (CX + 0.8 * S, TOP + 0.6 * S);
            k[10] = (CX + 0.25 * S, TOP - 0.1 * S);
        }
        Some(k)
    });
    assert_eq!(only(&obs), [], "{:?}", cues(&obs));
}

#[test]
fn swaying_from_side_to_side_while_standing_is_staggering() {
    let obs = run(8.0, |t| {
        let mut k = standing();
        let lean = 0.6 * S * ((2.0 * std::f64::consts::PI * 0.7 * t).sin() as f32);
        // Shoulders and head over the hips, swinging left and right.
        for p in k.iter_mut().take(11) {
            p.0 += lean;
        }
        Some(k)
    });
    assert_eq!(only(&obs), [Cue::Staggering]);

    // Standing still is not staggering.
    let obs = run(8.0, |_| Some(standing()));
    assert_eq!(only(&obs), []);
}

#[test]
fn leaning_one_way_and_then_the_other_once_is_no_sway() {
    // Walking in bent forward (1.5 s), then standing leaning back to drink
    // (3 s): each side held, never swung back: not staggering.
    let obs = run(8.0, |t| {
        let mut k = standing();
        let lean = if t < 1.5 { 0.5 * S } else { -0.5 * S };
        for p in k.iter_mut().take(11) {
            p.0 += lean;
        }
        Some(k)
    });
    assert_eq!(only(&obs), [], "{:?}", cues(&obs));
}

#[test]
fn drinking_from_a_bottle_turned_side_on_is_no_wave() {
    // Side-on, the shoulders are a quarter as far apart; the hand holds a
    // bottle at the mouth, tipping it a few pixels back and forth.
    let obs = run(8.0, |t| {
        let mut k = standing();
        for p in k.iter_mut() {
            p.0 = CX + (p.0 - CX) * 0.25;
        }
        let nose = k[0];
        let tip = 3.0 * ((2.0 * std::f64::consts::PI * 1.5 * t).sin() as f32);
        k[10] = (nose.0 + 6.0 + tip, nose.1 + 4.0);
        k[8] = (nose.0 + 8.0, nose.1 + 0.9 * S);
        Some(k)
    });
    assert_eq!(only(&obs), [], "{:?}", cues(&obs));
}

#[test]
fn presence_comes_and_goes_with_the_person() {
    let obs = run(12.0, |t| (2.0..6.0).contains(&t).then(standing));
    let p: Vec<(f64, Presence)> = obs
        .iter()
        .filter_map(|o| match o {
            Observed::Presence { t, presence } => Some((*t, *presence)),
            _ => None,
        })
        .collect();
    assert_eq!(p.len(), 2, "{p:?}");
    assert_eq!(p[0].1, Presence::Present);
    assert!(p[0].0 < 2.3);
    assert_eq!(p[1].1, Presence::Absent);
    assert!(p[1].0 > 8.0 && p[1].0 < 9.5, "{p:?}");
}

#[test]
fn missing_keypoints_count_as_missing() {
    // Shoulders below 0.35 confidence: no body, so no gesture can fire.
    let mut pl = Pipeline::new(Settings::default(), Box::new(RuleClassifier::default()));
    let mut out = Vec::new();
    for i in 0..60 {
        let t = i as f64 / FPS;
        let mut p = person(&waving(2.0)(t).unwrap());
        p.keypoints[5][2] = 0.3;
        p.keypoints[6][2] = 0.3;
        out.extend(
            pl.push(&PoseFrame {
                t,
                width: 640,
                height: 360,
                persons: vec![p],
                camera: None,
            })
            .unwrap(),
        );
    }
    assert_eq!(only(&out), []);
}

/// The standing person seen lower and foreshortened, as a body going down
/// toward an elevated camera looks: everything `squash` as tall, `spread`
/// as wide, and moved down by `down` standing heights (the box is 6 S tall).
fn lowered(down: f32, squash: f32, spread: f32) -> Pts {
    let mut k = standing();
    for p in &mut k {
        *p = (
            CX + (p.0 - CX) * spread,
            TOP + (p.1 - TOP) * squash + down * 6.0 * S,
        );
    }
    k
}

fn ease(t: f64, from: f64, secs: f64) -> f32 {
    ((t - from) / secs).clamp(0.0, 1.0) as f32
}

#[test]
fn a_fall_toward_an_elevated_camera_is_a_possible_collapse() {
    // The box ends only 0.87 as wide as tall (the aspect rule needs 1.35),
    // but the hips drop by two thirds of the standing height in 0.8 s.
    let obs = run(8.0, |t| {
        let p = ease(t, 3.0, 0.8);
        Some(lowered(p, 1.0 - 0.65 * p, 1.0 + 0.3 * p))
    });
    let c = cues(&obs);
    assert_eq!(only(&obs), [Cue::PossibleCollapse], "{c:?}");
    assert!(c[0].0 > 3.0 && c[0].0 < 4.5, "{c:?}");

    // An installer who asks for a drop of the whole standing height gets
    // only the aspect rule, which this fall does not meet (and, with the
    // person-down rule given a minute, nothing else within the clip).
    let cfg: nuni::config::Config =
        toml::from_str("[perception]\ncollapse_hip_drop_share = 0.9\ndown_s = 60.0\n").unwrap();
    let obs = run_with(Settings::from_config(&cfg.perception), 8.0, |t| {
        let p = ease(t, 3.0, 0.8);
        Some(lowered(p, 1.0 - 0.65 * p, 1.0 + 0.3 * p))
    });
    assert_eq!(only(&obs), [], "{:?}", cues(&obs));
}

#[test]
fn sitting_down_is_not_a_collapse() {
    // Hips down by 0.3 of the standing height, the box as wide as 0.84 of
    // its height: a chair, not the floor.
    let obs = run(8.0, |t| {
        let p = ease(t, 3.0, 1.0);
        Some(lowered(0.5 * p, 1.0 - 0.4 * p, 1.0 + 1.2 * p))
    });
    assert_eq!(only(&obs), [], "{:?}", cues(&obs));
}

#[test]
fn a_hand_resting_on_the_head_is_no_palm() {
    let obs = run(6.0, |t| {
        let mut k = standing();
        if t >= 0.5 {
            // Above the shoulders, 0.65 shoulder widths from the nose.
            k[8] = (CX + 0.7 * S, TOP + 0.9 * S);
            k[10] = (CX + 0.65 * S, TOP + 0.45 * S);
            jitter(&mut k, t, 0.3);
        }
        Some(k)
    });
    assert!(!only(&obs).contains(&Cue::Palm), "{:?}", cues(&obs));
}

#[test]
fn a_raised_hand_turned_side_on_is_no_palm() {
    let obs = run(4.0, |t| {
        let mut k = standing();
        // Turned side-on: the shoulders and hips nearly overlap.
        for p in &mut k {
            p.0 = CX + (p.0 - CX) * 0.3;
        }
        if t >= 0.5 {
            k[8] = (CX + 0.9 * S, TOP + 1.1 * S);
            k[10] = (CX + 1.1 * S, TOP + 0.55 * S);
            jitter(&mut k, t, 0.3);
        }
        Some(k)
    });
    assert!(!only(&obs).contains(&Cue::Palm), "{:?}", cues(&obs));
}

/// Ten seconds lying still in a posture made standing (the whole body
/// then turned 90 degrees about the feet): the cues it fires.
fn lying_in(posture: impl Fn(&mut Pts)) -> Vec<Observed> {
    let (fx, fy) = (CX, TOP + 5.4 * S);
    run(10.0, |t| {
        let mut k = standing();
        posture(&mut k);
        jitter(&mut k, t, 0.3);
        for p in &mut k {
            let (dx, dy) = (p.0 - fx, p.1 - fy);
            *p = (fx - dy, fy + dx);
        }
        Some(k)
    })
}

#[test]
fn hands_resting_on_the_chest_while_lying_are_not_clutching() {
    let obs = lying_in(|k| {
        k[9] = (CX - 0.1 * S, TOP + 1.7 * S);
        k[10] = (CX + 0.1 * S, TOP + 1.75 * S);
    });
    assert_eq!(only(&obs), [], "{:?}", cues(&obs));
}

#[test]
fn a_hand_on_the_forehead_while_lying_is_no_headache() {
    // The hand at the temple, by the ear.
    let obs = lying_in(|k| {
        k[8] = (CX + 0.6 * S, TOP + 0.8 * S);
        k[10] = (CX + 0.35 * S, TOP + 0.35 * S);
    });
    assert_eq!(only(&obs), [], "{:?}", cues(&obs));
}

#[test]
fn a_hand_at_the_chin_with_the_head_bowed_is_not_clutching() {
    let obs = run(10.0, |t| {
        let mut k = standing();
        // Head bowed over the hand (thinking, eating): nose and eyes lower.
        for p in k.iter_mut().take(3) {
            p.1 += 0.5 * S;
        }
        k[8] = (CX + 0.4 * S, TOP + 2.0 * S);
        k[10] = (CX, TOP + 1.35 * S);
        jitter(&mut k, t, 0.3);
        Some(k)
    });
    assert_eq!(only(&obs), [], "{:?}", cues(&obs));
}

/// The same posture `scale` times as large, its feet moved to `(x, y)`.
fn placed(k: &Pts, scale: f32, x: f32, y: f32) -> Pts {
    let (fx, fy) = (CX, TOP + 5.4 * S);
    k.map(|p| (x + (p.0 - fx) * scale, y + (p.1 - fy) * scale))
}

#[test]
fn a_fall_behind_a_seated_visitor_nearer_the_camera_is_still_a_collapse() {
    // The visitor, larger (nearer) and still, is who the tracker follows;
    // the resident behind them falls at 3 s.
    let visitor = person(&placed(&lowered(0.0, 0.7, 1.1), 1.6, 520.0, 350.0));
    let obs = run_people(Settings::default(), 8.0, |t| {
        let fall = tilted(90.0 * ((t - 3.0) / 0.8).clamp(0.0, 1.0));
        vec![visitor.clone(), person(&placed(&fall, 0.6, 200.0, 200.0))]
    });
    let c = cues(&obs);
    assert_eq!(only(&obs), [Cue::PossibleCollapse], "{c:?}");
    assert!(c[0].0 > 3.0 && c[0].0 < 4.5, "{c:?}");
    // Still visitor, falling resident: no company at any time.
    assert!(!obs.iter().any(|o| matches!(o, Observed::Company { .. })));
}

#[test]
fn a_fall_toward_the_camera_cut_off_by_the_frame_is_a_collapse() {
    // The hips come down by most of the standing height and the torso
    // tips past 45 degrees, but the box, cut by the frame's lower edge,
    // stays taller than wide.
    let obs = run_people(Settings::default(), 8.0, |t| {
        let p = ease(t, 3.0, 0.8);
        let k = placed(
            &tilted(60.0 * p as f64),
            1.0 + 0.5 * p,
            CX,
            TOP + 5.4 * S + p * 160.0,
        );
        let mut body = person(&k);
        let cut = (body.bbox[3]).min(360.0);
        let tall = cut - body.bbox[1];
        body.bbox = [
            body.bbox[0],
            body.bbox[1],
            body.bbox[0] + (0.7 * tall).min(body.width()),
            cut,
        ];
        vec![body]
    });
    let c = cues(&obs);
    assert_eq!(only(&obs), [Cue::PossibleCollapse], "{c:?}");
    assert!(c[0].0 > 3.0 && c[0].0 < 4.5, "{c:?}");
}

#[test]
fn walking_toward_an_elevated_camera_is_not_a_collapse() {
    // Upright all the way, the body coming down the image and growing as
    // it nears: the hips drop by more than the standing height.
    let obs = run_people(Settings::default(), 8.0, |t| {
        let p = ease(t, 2.0, 3.0);
        vec![person(&placed(
            &standing(),
            1.0 + 0.6 * p,
            CX,
            TOP + 5.4 * S + p * 150.0,
        ))]
    });
    assert_eq!(only(&obs), [], "{:?}", cues(&obs));
}

/// Sitting on a chair or a bed edge, facing the camera: hips at chair
/// height, knees forward, feet on the floor.
fn seated() -> Pts {
    let mut k = standing();
    for p in k.iter_mut().take(11) {
        p.1 += 1.6 * S;
    }
    for i in [11, 12] {
        k[i].1 = TOP + 3.8 * S;
    }
    for i in [13, 14] {
        k[i] = (k[i].0 + 1.5 * S, TOP + 3.9 * S);
    }
    k
}

/// `k` with the upper body (head, shoulders, arms) turned `deg` degrees
/// about the hips: lying back.
fn leaning_back(k: &Pts, deg: f32) -> Pts {
    let pivot = ((k[11].0 + k[12].0) / 2.0, (k[11].1 + k[12].1) / 2.0);
    let (s, c) = (deg.to_radians().sin(), deg.to_radians().cos());
    let mut out = *k;
    for p in out.iter_mut().take(11) {
        let (dx, dy) = (p.0 - pivot.0, p.1 - pivot.1);
        *p = (pivot.0 + dx * c + dy * s, pivot.1 - dx * s + dy * c);
    }
    out
}

#[test]
fn sitting_on_the_bed_then_lying_back_on_it_is_not_a_collapse() {
    // Standing until 2 s, seated from 2.5 s, lying back at 4 s: within the
    // 4 s window of standing, but with a pause on the seat.
    let obs = run(8.0, |t| {
        Some(match t {
            t if t < 2.0 => standing(),
            t if t < 4.0 => seated(),
            t => leaning_back(&seated(), 85.0 * ease(t, 4.0, 0.5)),
        })
    });
    assert_eq!(only(&obs), [], "{:?}", cues(&obs));
}

#[test]
fn falling_off_a_chair_after_sitting_a_while_is_a_collapse() {
    // Seated for five seconds (longer than the fall window), then on the
    // floor in half a second.
    let obs = run(10.0, |t| {
        Some(if t < 6.0 {
            seated()
        } else {
            let p = ease(t, 6.0, 0.5);
            if p < 1.0 { seated() } else { lying() }
        })
    });
    let c = cues(&obs);
    assert_eq!(only(&obs), [Cue::PossibleCollapse], "{c:?}");
    assert!(c[0].0 > 6.0 && c[0].0 < 7.5, "{c:?}");
}

#[test]
fn the_main_persons_bearing_at_most_five_times_a_second_and_only_while_tracked() {
    // Someone standing for 2 s, gone for 2 s (nothing tracked), back.
    let obs = run(6.0, |t| (!(2.0..4.0).contains(&t)).then(standing));
    type Seen = (f64, f64, f64, Option<(f64, f64)>);
    let bearings: Vec<Seen> = obs
        .iter()
        .filter_map(|o| match *o {
            Observed::Bearing { t, x, y, head } => Some((t, x, y, head)),
            _ => None,
        })
        .collect();
    assert!(bearings.len() >= 15, "{bearings:?}");
    assert!(
        bearings.windows(2).all(|w| w[1].0 - w[0].0 >= 0.2 - 1e-9),
        "more than 5 a second: {bearings:?}"
    );
    assert!(
        bearings.iter().all(|b| !(2.0..4.0).contains(&b.0)),
        "a bearing with nobody there: {bearings:?}"
    );
    // The standing figure's box centre and nose, as fractions of 640x360.
    let k = standing();
    let p = person(&k);
    let (_, x, y, head) = bearings[0];
    assert!((x - f64::from(p.bbox[0] + p.bbox[2]) / 2.0 / 640.0).abs() < 1e-6);
    assert!((y - f64::from(p.bbox[1] + p.bbox[3]) / 2.0 / 360.0).abs() < 1e-6);
    let (hx, hy) = head.expect("the nose is seen");
    assert!((hx - f64::from(k[0].0) / 640.0).abs() < 1e-6);
    assert!((hy - f64::from(k[0].1) / 360.0).abs() < 1e-6);
}
