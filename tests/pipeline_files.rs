//! Pipeline files: every kind of mistake is reported with its file, line and key.

mod common;

use lidarflow::pipeline::{pipeline_schema, PipelineFile};

const GOOD: &str = r#"
[pipeline]
name = "t"
queue = 3

[[node]]
id = "source"
op = "bench-source"
frames = 5
points = 10

[[node]]
id = "stage"
op = "identity"
inputs = ["source"]
replicas = 2

[[node]]
id = "sink"
op = "null-sink"
inputs = ["stage"]
"#;

/// Replace the first occurrence of `from` in the good file and parse/resolve it.
fn error_of(from: &str, to: &str) -> String {
    assert!(GOOD.contains(from), "test text must contain {from:?}");
    let text = GOOD.replacen(from, to, 1);
    match PipelineFile::parse(&text, "t.toml").and_then(|f| f.resolve().map(|_| ())) {
        Ok(()) => panic!("expected an error for {to:?}"),
        Err(e) => e.to_string(),
    }
}

fn assert_located(message: &str, line: usize, key: &str) {
    let at = format!("t.toml:{line}:");
    assert!(message.starts_with(&at), "expected {at} in: {message}");
    assert!(
        message.contains(&format!("`{key}`")),
        "expected key `{key}` in: {message}"
    );
}

#[test]
fn good_file_resolves_with_defaults_and_pipeline_settings() {
    let file = PipelineFile::parse(GOOD, "t.toml").unwrap();
    let resolved = file.resolve().unwrap();
    assert_eq!(resolved.name, "t");
    let ids: Vec<&str> = resolved.nodes.iter().map(|n| n.id.as_str()).collect();
    assert_eq!(ids, ["source", "stage", "sink"]);
    assert_eq!(resolved.nodes[0].params.int("frames"), 5);
    assert_eq!(resolved.nodes[0].params.int("seed"), 0, "defaults are filled in");
    assert_eq!(resolved.nodes[1].config.replicas, 2);
    assert_eq!(resolved.nodes[2].config.queue, 3, "pipeline defaults reach every node");
}

#[test]
fn unknown_operator_names_line_and_key() {
    let m = error_of(r#"op = "null-sink""#, r#"op = "nul-sink""#);
    assert_located(&m, 20, "sink.op");
    assert!(
        m.contains("unknown operator 'nul-sink'") && m.contains("null-sink"),
        "{m}"
    );
}

#[test]
fn unknown_key_names_line_and_key() {
    let m = error_of("points = 10", "points = 10\npionts = 3");
    assert_located(&m, 11, "source.pionts");
    assert!(m.contains("frames"), "lists the operator's keys: {m}");
    let m = error_of("queue = 3", "queue = 3\nspeed = 1");
    assert_located(&m, 5, "pipeline.speed");
}

#[test]
fn missing_input_names_line_and_key() {
    let m = error_of(r#"inputs = ["stage"]"#, r#"inputs = ["stgae"]"#);
    assert_located(&m, 21, "sink.inputs");
    assert!(m.contains("'stgae' is not a node"), "{m}");
}

#[test]
fn operator_without_inputs_is_located_at_its_node() {
    let m = error_of("inputs = [\"source\"]\n", "");
    assert_located(&m, 12, "stage.inputs");
    assert!(m.contains("exactly one input"), "{m}");
}

#[test]
fn cycle_names_line_and_key() {
    let m = error_of(r#"inputs = ["source"]"#, r#"inputs = ["sink"]"#);
    assert_located(&m, 15, "stage.inputs");
    assert!(m.contains("sink"), "{m}");
    // A cycle between two operators.
    let text = GOOD.replacen(r#"inputs = ["source"]"#, r#"inputs = ["other"]"#, 1)
        + "\n[[node]]\nid = \"other\"\nop = \"identity\"\ninputs = [\"stage\"]\n";
    let m = PipelineFile::parse(&text, "t.toml")
        .unwrap()
        .resolve()
        .err()
        .unwrap()
        .to_string();
    assert_located(&m, 15, "stage.inputs");
    assert!(m.contains("cycle"), "{m}");
}

#[test]
fn bad_values_name_line_and_key() {
    let m = error_of("frames = 5", r#"frames = "five""#);
    assert_located(&m, 9, "source.frames");
    assert!(m.contains("expected int") && m.contains("string"), "{m}");
    let m = error_of("replicas = 2", "replicas = 0");
    assert_located(&m, 16, "stage.replicas");
    assert!(m.contains("out of range"), "{m}");
    let m = error_of("queue = 3", r#"policy = "drop-newest""#);
    assert_located(&m, 4, "pipeline.policy");
    assert!(m.contains("block, drop-oldest"), "{m}");
}

#[test]
fn replicas_on_a_stateful_operator_are_rejected() {
    let m = error_of("points = 10", "points = 10\nreplicas = 2");
    assert_located(&m, 11, "source.replicas");
}

#[test]
fn duplicate_and_missing_ids_are_located() {
    let m = error_of(r#"id = "stage""#, r#"id = "source""#);
    assert_located(&m, 13, "source.id");
    assert!(m.contains("duplicate"), "{m}");
    let m = error_of("id = \"sink\"\n", "");
    assert_located(&m, 18, "node.id");
    assert!(m.contains("missing key 'id'"), "{m}");
}

#[test]
fn invalid_toml_names_its_line() {
    let m = error_of("frames = 5", "frames = = 5");
    assert!(m.starts_with("t.toml:9:"), "{m}");
    assert!(m.contains("invalid TOML"), "{m}");
    let m = error_of("[pipeline]", "[pipelines]");
    assert_located(&m, 2, "pipelines");
}

#[test]
fn set_overrides_are_typed_by_their_parameter() {
    let mut file = PipelineFile::parse(GOOD, "t.toml").unwrap();
    file.set("source.frames=7").unwrap();
    file.set("stage.replicas=3").unwrap();
    file.set("sink.queue=9").unwrap();
    let r = file.resolve().unwrap();
    assert_eq!(r.nodes[0].params.int("frames"), 7);
    assert_eq!(r.nodes[1].config.replicas, 3);
    assert_eq!(r.nodes[2].config.queue, 9);

    let mut file = PipelineFile::parse(GOOD, "t.toml").unwrap();
    file.set("source.frames=lots").unwrap();
    let m = file.resolve().err().unwrap().to_string();
    assert!(
        m.starts_with("--set source.frames=lots") && m.contains("`source.frames`"),
        "{m}"
    );

    let mut file = PipelineFile::parse(GOOD, "t.toml").unwrap();
    let m = file.set("nosuch.path=x").unwrap_err().to_string();
    assert!(
        m.contains("no node 'nosuch'") && m.contains("source, stage, sink"),
        "{m}"
    );
    assert!(file.set("source=3").is_err());
}

#[test]
fn a_set_pipeline_runs_with_its_overrides() {
    let mut file = PipelineFile::parse(GOOD, "t.toml").unwrap();
    file.set("source.frames=11").unwrap();
    let report = common::run_to_end(&file);
    assert_eq!(report.node("sink").unwrap().frames_in, 11);
    assert_eq!(report.node("sink").unwrap().op, "null-sink");
}

#[test]
fn shipped_pipelines_resolve() {
    let mut checked = 0;
    for folder in ["pipelines", "pipelines/distributed"] {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(folder);
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let file = PipelineFile::load(&path).unwrap();
                file.resolve().unwrap_or_else(|e| panic!("{e}"));
                checked += 1;
            }
        }
    }
    assert!(checked >= 7, "the shipped pipelines were found ({checked})");
}

#[test]
fn committed_json_schema_matches_the_registry() {
    let committed =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/data_schema/pipeline.schema.json")).unwrap();
    assert_eq!(
        committed,
        pipeline_schema(),
        "regenerate with `lidarflow schema > data_schema/pipeline.schema.json`"
    );
    let schema: serde_json::Value = serde_json::from_str(&committed).unwrap();
    let ops: Vec<&str> = schema["properties"]["node"]["items"]["oneOf"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["title"].as_str().unwrap())
        .collect();
    let registered: Vec<&str> = lidarflow::ops::registry().iter().map(|s| s.name).collect();
    assert_eq!(ops, registered);
}

/// A node of the old form (before 0.2): `op` with the `edge` switch and keys
/// that only some of its values used.
#[cfg(feature = "zenoh")]
fn old_form(op: &str, edge: &str, extra: &str) -> String {
    format!("[[node]]\nid = \"source\"\nop = \"bench-source\"\n\n[[node]]\nid = \"mid\"\nop = \"{op}\"\nedge = \"{edge}\"\njob = \"j\"\n{extra}\n")
}

#[cfg(feature = "zenoh")]
#[test]
fn the_old_edge_switch_builds_the_operators_it_became() {
    let cases = [
        ("zenoh-sink", "work", "window = 3\nprefix = \"x/\"", "work-queue"),
        ("zenoh-sink", "results", "congestion = \"drop\"", "result-sink"),
        ("zenoh-source", "work", "key = \"k\"", "worker-source"),
        ("zenoh-source", "results", "redo_after = 2.0", "collector"),
    ];
    for (op, edge, extra, now) in cases {
        let mut text = old_form(op, edge, extra);
        let sink_side = op == "zenoh-sink";
        if sink_side {
            text = text.replace("id = \"mid\"", "id = \"mid\"\ninputs = [\"source\"]");
        } else {
            // A source of its own: drop the bench source and feed a sink.
            text = text.replace("[[node]]\nid = \"source\"\nop = \"bench-source\"\n\n", "")
                + "\n[[node]]\nid = \"sink\"\nop = \"null-sink\"\ninputs = [\"mid\"]\n";
        }
        let file = PipelineFile::parse(&text, "old.toml").unwrap();
        let resolved = file.resolve().unwrap_or_else(|e| panic!("{op} edge={edge}: {e}"));
        let node = resolved.nodes.iter().find(|n| n.id == "mid").unwrap();
        assert_eq!(node.spec.name, now, "{op} with edge = {edge}");
        assert_eq!(node.params.str("job"), "j");
    }
    // The parameters keep their meaning under the new name.
    let file = PipelineFile::parse(
        &old_form("zenoh-sink", "work", "window = 3").replace("id = \"mid\"", "id = \"mid\"\ninputs = [\"source\"]"),
        "old.toml",
    )
    .unwrap();
    let resolved = file.resolve().unwrap();
    assert_eq!(resolved.nodes[1].params.int("window"), 3);
}

#[cfg(feature = "zenoh")]
#[test]
fn the_new_operators_refuse_keys_of_the_old_form() {
    let text = "[[node]]\nid = \"source\"\nop = \"collector\"\nedge = \"results\"\n\n[[node]]\nid = \"sink\"\nop = \"null-sink\"\ninputs = [\"source\"]\n";
    let e = PipelineFile::parse(text, "new.toml")
        .unwrap()
        .resolve()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("source.edge") && e.contains("unknown key"), "{e}");
    // And the live zenoh-source no longer knows the edge parameters.
    let text = "[[node]]\nid = \"source\"\nop = \"zenoh-source\"\nkey = \"k\"\nwindow = 3\n\n[[node]]\nid = \"sink\"\nop = \"null-sink\"\ninputs = [\"source\"]\n";
    let e = PipelineFile::parse(text, "new.toml")
        .unwrap()
        .resolve()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("source.window") && e.contains("unknown key"), "{e}");
}

#[test]
fn optional_parameters_stay_unset_until_given() {
    let text = "[[node]]\nid = \"source\"\nop = \"bench-source\"\n\n[[node]]\nid = \"expand\"\nop = \"expand\"\ninputs = [\"source\"]\nangle_deg = 5.0\n\n[[node]]\nid = \"sink\"\nop = \"null-sink\"\ninputs = [\"expand\"]\n";
    let resolved = PipelineFile::parse(text, "t.toml").unwrap().resolve().unwrap();
    let p = &resolved.nodes[1].params;
    assert_eq!(p.optional_float("angle_deg"), Some(5.0));
    assert_eq!(p.optional_float("curvature"), None);
    assert_eq!(p.optional_int("k"), None);
    // 0 no longer stands for "the profile's": it is out of range.
    let zero = text.replace("angle_deg = 5.0", "k = 0");
    let e = PipelineFile::parse(&zero, "t.toml")
        .unwrap()
        .resolve()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("expand.k") && e.contains("out of range"), "{e}");
}

#[test]
fn the_zenoh_table_is_set_once_and_a_single_value_is_a_list_of_one() {
    let mut file = PipelineFile::parse(&format!("[zenoh]\nmode = \"client\"\n{GOOD}"), "t.toml").unwrap();
    file.set("zenoh.connect=tcp/127.0.0.1:7447").unwrap();
    let resolved = file.resolve().unwrap();
    assert_eq!(resolved.zenoh.mode, "client");
    assert_eq!(resolved.zenoh.connect, vec!["tcp/127.0.0.1:7447".to_string()]);
    assert_eq!(resolved.zenoh.listen, Vec::<String>::new());
    assert!(!resolved.zenoh.scouting);
    // The same in the file: a string where a list is wanted.
    let text = format!("[zenoh]\nlisten = \"tcp/127.0.0.1:7448\"\n{GOOD}");
    let resolved = PipelineFile::parse(&text, "t.toml").unwrap().resolve().unwrap();
    assert_eq!(resolved.zenoh.listen, vec!["tcp/127.0.0.1:7448".to_string()]);
    // Mistakes are located like any other.
    let mut file = PipelineFile::parse(GOOD, "t.toml").unwrap();
    file.set("zenoh.scouting=maybe").unwrap();
    let message = file.resolve().err().unwrap().to_string();
    assert!(
        message.contains("--set zenoh.scouting=maybe") && message.contains("bool"),
        "{message}"
    );
    let message = PipelineFile::parse(&format!("[zenoh]\nconnect = 7\n{GOOD}"), "t.toml")
        .unwrap()
        .resolve()
        .err()
        .unwrap()
        .to_string();
    assert_located(&message, 2, "zenoh.connect");
}

/// The `lidarflow` binary run with `args` from the repository root, to its end.
fn lidarflow_in_root(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_lidarflow"))
        .args(args)
        .current_dir(common::root())
        .output()
        .unwrap()
}

#[test]
fn a_refused_set_on_the_command_line_is_reported_once_and_runs_nothing() {
    let out = lidarflow_in_root(&["run", "pipelines/demo.toml", "--set", "merge.absorb_by=size"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let said = "--set merge.absorb_by=size: `merge.absorb_by`: 'size' is not one of edges, height";
    assert_eq!(stderr.matches(said).count(), 1, "{stderr}");
    assert!(stderr.starts_with(&format!("error: {said}")), "{stderr}");
    assert!(!stderr.contains("running pipeline"), "{stderr}");
}

#[test]
fn bench_pipeline_runs_every_stage_of_the_shipped_replay_on_a_simulated_drive() {
    let out = lidarflow_in_root(&["bench", "pipeline", "--frames", "2"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("simulated HDL-64 drive (seed 300"), "{text}");
    assert!(text.contains(": 2 frames in "), "{text}");
    // Every stage of replay.toml saw both frames.
    for node in [
        "source", "geometry", "expand", "merge", "segment", "detect", "sink", "rerun",
    ] {
        let row = text
            .lines()
            .find(|l| l.split_whitespace().next() == Some(node))
            .unwrap_or_else(|| panic!("no row for {node}: {text}"));
        let counts: Vec<&str> = row.split_whitespace().skip(2).take(2).collect();
        let expect = if node == "source" { ["0", "2"] } else { ["2", "2"] };
        assert_eq!(counts, expect, "{row}");
    }
}
