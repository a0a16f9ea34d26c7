//! Config parsing: every level refuses keys it does not know, naming where.

use vitped::config::Config;

const STREAM: &str = r#"{ "kind": "nonvisual", "name": "bbox", "features": ["bbox"], "d_model": 8, "heads": 2, "layers": 1, "mlp_dim": 8 }"#;

fn parse(streams: &str, fusion: &str, extra: &str) -> Result<Config, String> {
    Config::parse(&format!(
        r#"{{ "format": "vitped-1", "streams": [{streams}], "fusion": {fusion} {extra} }}"#
    ))
    .map_err(|e| e.to_string())
}

#[test]
fn a_valid_config_parses() {
    parse(STREAM, r#"{ "kind": "gap" }"#, "").unwrap();
    parse(STREAM, r#"{ "kind": "concat_ffn", "hidden": [4] }"#, "").unwrap();
}

#[test]
fn unknown_keys_are_refused_at_every_level() {
    let e = parse(STREAM, r#"{ "kind": "gap", "hidden": [64] }"#, "").unwrap_err();
    assert!(
        e.contains("config") && e.contains("unknown field `hidden`"),
        "{e}"
    );
    let e = parse(STREAM, r#"{ "kind": "gap" }"#, r#", "frame": 16"#).unwrap_err();
    assert!(e.contains("unknown field `frame`"), "{e}");
    let s = STREAM.replace("\"layers\"", "\"layer\"");
    let e = parse(&s, r#"{ "kind": "gap" }"#, "").unwrap_err();
    assert!(e.contains("unknown field `layer`"), "{e}");
    let e = parse(
        STREAM,
        r#"{ "kind": "lstm", "proj_dim": 4, "hidden_size": 4, "x": 1 }"#,
        "",
    )
    .unwrap_err();
    assert!(e.contains("unknown field `x`"), "{e}");
}

#[test]
fn a_stream_kind_must_be_known() {
    let s = STREAM.replace("nonvisual", "radar");
    let e = parse(&s, r#"{ "kind": "gap" }"#, "").unwrap_err();
    assert!(
        e.contains("unknown variant `radar`") && e.contains("nonvisual"),
        "{e}"
    );
}
