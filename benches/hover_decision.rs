//! The pilot's decision under the learned hover value (`_core::hover_decision`), one per
//! held-out topology 1000-1019 on one thread: for instruction counts that machine load
//! does not change, and a hash of the waypoints (to check that a change leaves them
//! bit-identical).
//!
//! ```text
//! .venv/bin/python benches/hover_decision_inputs.py runs/hover_decision.txt
//! cargo bench --no-run --bench hover_decision
//! valgrind --tool=callgrind target/release/deps/hover_decision-<hash> runs/hover_decision.txt 1
//! ```
//!
//! The second argument repeats the 20 decisions (default 50). It prints the time per
//! decision (median over the topologies of the mean over the repeats, and the slowest) and
//! the hash. A third argument deals each decision out in steps of that many points (the
//! pilot's `act`: `thzcore.pilot.DECISION_POINTS`, 128) and prints the time per step too;
//! the hash must be the one-shot's.

use std::time::Instant;

use _core::hover_decision::{best_candidate, Decision, Search};
use _core::hover_value::{Dense, HoverValue, SnrModel};

fn numbers(words: &[&str]) -> Vec<f64> {
    words.iter().map(|w| w.parse().expect("a number")).collect()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let Some(path) = args.first() else {
        eprintln!("usage: hover_decision INPUTS_FILE [repeats]");
        return;
    };
    let repeats: usize = args.get(1).map_or(50, |s| s.parse().expect("repeats: a positive integer"));
    let points: Option<usize> = args.get(2).map(|s| s.parse().expect("points: a positive integer"));
    let text = std::fs::read_to_string(path).expect("the inputs file");
    let (mut snr, mut search) = (
        None,
        Search { area_m: 0.0, h_min: 0.0, h_max: 0.0, grid_xy: 0, altitudes: vec![], starts: 1, steps_m: vec![] },
    );
    let (mut pair, mut link, mut tops) = (vec![], vec![], vec![]);
    for line in text.lines() {
        let words: Vec<&str> = line.split_whitespace().collect();
        let v = || numbers(&words[1..]);
        match words[0] {
            "snr" => {
                let v = v();
                snr = Some(SnrModel { log_c0: v[0], k_abs: v[1], los_a: v[2], los_b: v[3], n_uav: v[4] as u32 });
            }
            "box" => {
                let v = v();
                (search.area_m, search.h_min, search.h_max) = (v[0], v[1], v[2]);
            }
            "grid" => search.grid_xy = v()[0] as usize,
            "altitudes" => search.altitudes = v(),
            "starts" => search.starts = v()[0] as usize,
            "steps" => search.steps_m = v(),
            "pair" | "link" => {
                let v = v();
                let (out, inputs) = (v[0] as usize, v[1] as usize);
                let layer = Dense::new(
                    words[0],
                    v[2..2 + out * inputs].to_vec(),
                    (out, inputs),
                    v[2 + out * inputs..].to_vec(),
                )
                .expect("a layer");
                if words[0] == "pair" {
                    pair.push(layer)
                } else {
                    link.push(layer)
                }
            }
            "topology" => {
                let v = v();
                let start = [v[0], v[1], v[2]];
                let sbs: Vec<[f64; 2]> = v[3..].chunks(2).map(|c| [c[0], c[1]]).collect();
                tops.push((start, sbs));
            }
            other => panic!("unknown line {other}"),
        }
    }
    let value = HoverValue::new(snr.expect("an snr line"), pair, link).expect("a value");
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    let (mut times, mut steps) = (vec![], vec![]);
    for (start, sbs) in &tops {
        let t0 = Instant::now();
        let mut best = [0.0; 3];
        for _ in 0..repeats {
            best = match points {
                None => best_candidate(&value, sbs, &[*start], &search).expect("a decision"),
                Some(points) => {
                    let mut d = Decision::new(&value, sbs, &[*start], search.clone()).expect("a decision");
                    while !d.is_done() {
                        let t = Instant::now();
                        best = d.step(points).expect("a step").expect("a point");
                        steps.push(t.elapsed().as_secs_f64());
                    }
                    best
                }
            };
        }
        times.push(t0.elapsed().as_secs_f64() / repeats as f64);
        for x in best {
            hash = (hash ^ x.to_bits()).wrapping_mul(0x0100_0000_01b3);
        }
    }
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    println!(
        "{} decisions x {repeats}: median {:.3} ms, slowest {:.3} ms; waypoints hash {hash:016x}",
        tops.len(),
        sorted[sorted.len() / 2] * 1e3,
        sorted[sorted.len() - 1] * 1e3
    );
    if let Some(points) = points {
        steps.sort_by(f64::total_cmp);
        println!(
            "{} steps of at most {points} points: median {:.3} ms, 99th percentile {:.3} ms, slowest {:.3} ms",
            steps.len(),
            steps[steps.len() / 2] * 1e3,
            steps[steps.len() * 99 / 100] * 1e3,
            steps[steps.len() - 1] * 1e3
        );
    }
}
