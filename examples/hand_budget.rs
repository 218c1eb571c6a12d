//! How far a database's answers move the hand from a base database's answers, and how much of
//! that move brings the hand nearer the people or farther from them, on the leave-one-subject-out
//! requests (each reach asked of the other people's primitives, as `evomotion quality loso` asks).
//!
//! ```sh
//! cargo run --release --example hand_budget -- BASE.json OTHER.json [--base-optimize] [--other-optimize] [--band-mm B]
//! ```
//!
//! Per reach, with `P` the chord-removed fingertip path on the 101 knots, `e = P_answer − P_real`
//! (the hand's error against the held-out person's real reach) and `Δ = e_other − e_base` (the
//! other answer's move from the base answer):
//! `‖e_other‖² = ‖e_base‖² + ‖Δ‖² + 2⟨e_base, Δ⟩`. A move that knows nothing of where the person
//! went has `⟨e_base, Δ⟩ ≈ 0` over many reaches, and then the other answers' RMS distance to the
//! people is `√(d_base² + δ²)`, `δ` the RMS move: the hand budget of a database or a correction
//! is spent quadratically, and a target of `1.05 d_base` allows `δ ≤ √(1.05² − 1) d_base`
//! (0.32 `d_base`). The example prints, over the reaches both answer: the base's and the other's
//! mean and RMS distance (mm), the RMS move `δ`, the correlation `ρ = Σ⟨e_base, Δ⟩ / √(Σ‖e_base‖²
//! Σ‖Δ‖²)`, and `√(d_base² + δ²)` beside the other's RMS distance.
//!
//! Both snapshots must hold the same reaches (primitive ids), e.g. `db_snapshots/human.json` and
//! an evolution of it.

use std::path::PathBuf;

use evomotion::generate::synthesize;
use evomotion::quality::{LosoOptions, held_out_request, others_database};
use evomotion::robot::fingertip::{chord_removed, fingertip_path};
use evomotion::snapshot::Snapshot;

struct Args {
    base: PathBuf,
    other: PathBuf,
    base_optimize: bool,
    other_optimize: bool,
    band_mm: Option<f64>,
}

fn args() -> Args {
    let mut paths = Vec::new();
    let (mut base_optimize, mut other_optimize, mut band_mm) = (false, false, None);
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        match a.as_str() {
            "--base-optimize" => base_optimize = true,
            "--other-optimize" => other_optimize = true,
            "--band-mm" => {
                let b = it.next().and_then(|b| b.parse::<f64>().ok());
                band_mm = Some(b.expect("--band-mm takes a number of millimetres"));
            }
            _ => paths.push(PathBuf::from(a)),
        }
    }
    let [base, other] = <[PathBuf; 2]>::try_from(paths)
        .expect("usage: hand_budget BASE.json OTHER.json [--base-optimize] [--other-optimize] [--band-mm B]");
    Args {
        base,
        other,
        base_optimize,
        other_optimize,
        band_mm,
    }
}

fn main() {
    let args = args();
    let load =
        |p: &PathBuf| Snapshot::load(p).unwrap_or_else(|e| panic!("loading {}: {e}", p.display()));
    let (base, other) = (load(&args.base), load(&args.other));
    let model = base.model();
    let mut data = model.make_data();
    let options = |optimize: bool, snapshot: &Snapshot| {
        LosoOptions {
            optimize,
            max_path_deviation_mm: args.band_mm,
        }
        .for_database(snapshot.database())
    };
    let (base_options, other_options) = (
        options(args.base_optimize, &base),
        options(args.other_optimize, &other),
    );
    let (mut n, mut refused) = (0usize, 0usize);
    let (mut sum_base, mut sum_other) = (0.0, 0.0);
    let (mut sq_base, mut sq_other, mut sq_move, mut cross) = (0.0, 0.0, 0.0, 0.0);
    for held in base.database().primitives() {
        let Some(held_other) = other
            .database()
            .primitives()
            .iter()
            .find(|p| p.id() == held.id())
        else {
            panic!("{} holds no reach {}", args.other.display(), held.id());
        };
        let mut answer = |snapshot: &Snapshot, held, options| {
            let fold = others_database(snapshot.database(), held).expect("the other people's");
            synthesize(model, &mut data, &fold, &held_out_request(held, options))
                .ok()
                .map(|s| s.trajectory)
        };
        let (Some(a), Some(b)) = (
            answer(&base, held, base_options),
            answer(&other, held_other, other_options),
        ) else {
            refused += 1;
            continue;
        };
        let path = |data: &mut _, samples| {
            chord_removed(&fingertip_path(model, data, samples).expect("a finite motion"))
        };
        let real = path(&mut data, held.real_samples());
        let (pa, pb) = (path(&mut data, a.samples()), path(&mut data, b.samples()));
        let knots = real.len() as f64;
        let (mut ea2, mut eb2, mut d2, mut c) = (0.0, 0.0, 0.0, 0.0);
        for ((ra, rb), r) in pa.iter().zip(&pb).zip(&real) {
            let (ea, eb) = (ra - r, rb - r);
            let d = eb - ea;
            ea2 += ea.norm_squared() / knots;
            eb2 += eb.norm_squared() / knots;
            d2 += d.norm_squared() / knots;
            c += ea.dot(&d) / knots;
        }
        n += 1;
        sum_base += ea2.sqrt();
        sum_other += eb2.sqrt();
        sq_base += ea2;
        sq_other += eb2;
        sq_move += d2;
        cross += c;
    }
    assert!(n > 0, "no reach answered by both");
    let nf = n as f64;
    let mm = |v: f64| 1e3 * v;
    let (rms_base, rms_other, rms_move) = (
        (sq_base / nf).sqrt(),
        (sq_other / nf).sqrt(),
        (sq_move / nf).sqrt(),
    );
    println!(
        "reaches answered by both: {n} ({refused} refused by one)\n\
         base  {}{}: mean {:.2} mm, RMS {:.2} mm from the people\n\
         other {}{}: mean {:.2} mm, RMS {:.2} mm from the people\n\
         the other's move from the base answers: RMS {:.2} mm; correlation with the base's error {:+.3}\n\
         sqrt(base RMS^2 + move^2) = {:.2} mm against the other's RMS {:.2} mm",
        args.base.display(),
        if args.base_optimize {
            " (optimize)"
        } else {
            ""
        },
        mm(sum_base / nf),
        mm(rms_base),
        args.other.display(),
        if args.other_optimize {
            " (optimize)"
        } else {
            ""
        },
        mm(sum_other / nf),
        mm(rms_other),
        mm(rms_move),
        cross / (sq_base * sq_move).sqrt(),
        mm((rms_base * rms_base + rms_move * rms_move).sqrt()),
        mm(rms_other),
    );
}
