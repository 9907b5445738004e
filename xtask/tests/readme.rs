//! README.md's table of the default run is the one generated from the recorded metrics
//! (`docs/figures/metrics_{on,off}.json`) and today's acceptance thresholds.

use std::path::Path;

#[test]
fn readme_run_table_is_the_generated_one() {
    let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    let fresh = xtask::readme::regenerate(root).expect("README.md has the markers");
    let now = std::fs::read_to_string(root.join("README.md")).unwrap();
    assert!(
        fresh == now,
        "README.md's run table is stale: run `cargo xtask docs` (scripts/update-figures does)"
    );
}

#[test]
fn vcan_doc_real_time_table_is_the_generated_one() {
    let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    let fresh = xtask::readme::regenerate_vcan_doc(root).expect("docs/vcan.md has the markers");
    let now = std::fs::read_to_string(root.join(xtask::readme::VCAN_DOC)).unwrap();
    assert!(
        fresh == now,
        "docs/vcan.md's real-time table is stale: run `cargo xtask docs` \
         (scripts/latency-figures does)"
    );
}

/// README.md holds no measured figure outside its generated tables: every number in its prose
/// is a fact of the scenario or a name, each in this list with where it is defined. A
/// measurement typed into README by hand goes stale; this test catches it.
#[test]
fn readme_prose_has_no_hand_written_figures() {
    // (token, the token that must follow it: its unit or noun, where the fact lives). A
    // number is allowed only with what it counts, so "20 s" (the run) passes and "20 µs" does
    // not.
    const ALLOWED: [(&str, &str, &str); 20] = [
        (
            "0.3–0.5",
            "N·m",
            "plant.disturbance.amp_nm of the default scenario",
        ),
        ("1", "ms,", "1 ms: the control period (plant.dt_s)"),
        (
            "14",
            "states,",
            "the plant's 14 states (host-hil/src/sim/plant.rs)",
        ),
        (
            "15",
            "%",
            "15 %: the nominal model's mass error (ControllerConfig::default)",
        ),
        (
            "2-link",
            "flexible-joint",
            "the arms (docs/derivation.md §1)",
        ),
        ("20", "s", "20 s: Scenario::default().duration_s"),
        ("20", "s)", "20 s: Scenario::default().duration_s"),
        ("200", "times", "200 draws: campaign::DEFAULT_DRAWS"),
        ("5", "s", "t ≥ 5 s: Scenario::default().settle_s"),
        ("Cortex-M4F", "*", "a name"),
        ("E2E,", "*", "a name"),
        ("RK4,", "*", "a name"),
        ("STM32G474,", "*", "a name"),
        ("can0", "*", "a name"),
        ("can0,", "*", "a name"),
        ("f32", "*", "a type"),
        ("f32,", "*", "a type"),
        ("f32/f64", "*", "types"),
        ("vcan0", "*", "a name"),
        ("vcan0,", "*", "a name"),
    ];
    let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    let text = std::fs::read_to_string(root.join("README.md")).unwrap();
    // Outside the generated blocks, code blocks and code spans.
    let mut prose = String::new();
    let mut in_generated = false;
    let mut in_code = false;
    for line in text.lines() {
        if line.starts_with("<!-- generated:") {
            in_generated = true;
        } else if line.starts_with("<!-- end generated:") {
            in_generated = false;
            continue;
        }
        if line.starts_with("```") {
            in_code = !in_code;
            continue;
        }
        if in_generated || in_code {
            continue;
        }
        let mut span = false;
        for c in line.chars() {
            if c == '`' {
                span = !span;
            } else if !span {
                prose.push(c);
            }
        }
        prose.push('\n');
    }
    let tokens: Vec<&str> = prose
        .split(|c: char| c.is_whitespace() || c == '|' || c == '(')
        .filter(|t| !t.is_empty())
        .collect();
    let bad: Vec<String> = tokens
        .iter()
        .enumerate()
        .filter(|(_, t)| t.chars().any(|c| c.is_ascii_digit()))
        .filter(|&(i, t)| {
            let next = tokens.get(i + 1).copied().unwrap_or("");
            let bare = t.trim_end_matches(')');
            !ALLOWED
                .iter()
                .any(|&(a, n, _)| (a == *t || a == bare) && (n == "*" || n == next))
        })
        .map(|(i, t)| format!("{t} {}", tokens.get(i + 1).copied().unwrap_or("")))
        .collect();
    assert!(
        bad.is_empty(),
        "README.md has numbers outside its generated tables: {bad:?}; generate them \
         (xtask/src/readme.rs) or, for a fact of the scenario, allow it here with its source"
    );
}

/// README is the entrance, read in a few minutes: what it is, the two commands, the results,
/// the crates, the commands, the tests, the documents. How-tos and measurement series live in
/// docs/.
const README_MAX_LINES: usize = 150;

#[test]
fn readme_stays_an_entrance() {
    let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    let text = std::fs::read_to_string(root.join("README.md")).unwrap();
    let n = text.lines().count();
    assert!(
        n <= README_MAX_LINES,
        "README.md has {n} lines (at most {README_MAX_LINES}): move how-tos and series to docs/"
    );
    // It starts with the two commands: the main job and every test.
    let first_block = text.split("```sh\n").nth(1).unwrap_or("");
    let first_block = first_block.split("```").next().unwrap_or("");
    let cmds: Vec<&str> = first_block.lines().collect();
    assert_eq!(cmds.len(), 2, "README's first code block: {cmds:?}");
    assert!(cmds[0].contains("hil -- run"), "{}", cmds[0]);
    assert!(cmds[1].starts_with("scripts/test"), "{}", cmds[1]);
    let ci = std::fs::read_to_string(root.join(".ci/run")).unwrap();
    assert!(
        ci.contains("scripts/test"),
        ".ci/run does not call README's test command"
    );
}
