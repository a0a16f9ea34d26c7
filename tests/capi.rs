//! The C API: its header is what cbindgen makes of `src/capi/`, and the C
//! example, compiled with `cc` against `libvitped.so`, prints the same
//! probabilities as `vitped run` on the shipped box model and the JAAD
//! excerpt.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn generated_header() -> String {
    let config = cbindgen::Config::from_file(root().join("cbindgen.toml")).expect("cbindgen.toml");
    // cbindgen follows mod.rs's `mod` items into the other files.
    let b = cbindgen::Builder::new()
        .with_config(config)
        .with_src(root().join("src/capi/mod.rs"));
    let mut out = Vec::new();
    b.generate()
        .expect("cbindgen reads src/capi")
        .write(&mut out);
    String::from_utf8(out).expect("UTF-8 header")
}

#[test]
fn the_header_is_what_cbindgen_makes_of_src_capi() {
    let want = generated_header();
    let have = std::fs::read_to_string(root().join("include/vitped.h")).unwrap_or_default();
    if have != want {
        let fresh = root().join("target/vitped.h.generated");
        std::fs::write(&fresh, &want).unwrap();
        panic!(
            "include/vitped.h differs from the header cbindgen makes of src/capi/: \
             `cp {} include/vitped.h` after checking the change",
            fresh.display()
        );
    }
    for f in [
        "vitped_session_predict",
        "vitped_last_error",
        "vitped_detector_detect",
    ] {
        assert!(want.contains(f), "{f} is missing from the header");
    }
}

/// The folder holding the `libvitped.so` built with this test (cargo
/// leaves the cdylib beside the test binaries; a build of other features,
/// such as CI's `--no-default-features` one, writes the same file, so the
/// example reads its model from a file rather than the embedded one).
fn library_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap().to_path_buf();
    assert!(
        deps.join("libvitped.so").exists(),
        "no libvitped.so in {} (the crate's cdylib)",
        deps.display()
    );
    deps
}

/// Compiles `examples/c/predict.c` as the C API's users would.
fn compile_example(tmp: &Path) -> PathBuf {
    compile_c(tmp, "predict")
}

/// Compiles `examples/c/NAME.c` against `libvitped.so`, warnings as errors.
fn compile_c(tmp: &Path, name: &str) -> PathBuf {
    let lib = library_dir();
    std::fs::create_dir_all(tmp).unwrap();
    let exe = tmp.join(name);
    let out = Command::new("cc")
        .args([
            "-std=c11",
            "-Wall",
            "-Wextra",
            "-Werror",
            &format!("examples/c/{name}.c"),
            "-Iinclude",
        ])
        .arg(format!("-L{}", lib.display()))
        .arg("-lvitped")
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .arg("-o")
        .arg(&exe)
        .current_dir(root())
        .output()
        .expect("cc (gcc or clang) must be installed to build the C example");
    assert!(
        out.status.success(),
        "cc failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

fn numbers(stdout: &[u8]) -> Vec<f32> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|l| {
            l.trim()
                .parse::<f32>()
                .unwrap_or_else(|_| panic!("not a number: {l:?}"))
        })
        .collect()
}

#[test]
fn the_c_example_prints_what_vitped_run_prints() {
    let tmp = common::tmp("capi-example");
    let exe = compile_example(&tmp);
    let c = Command::new(&exe).current_dir(root()).output().unwrap();
    assert!(c.status.success(), "{}", String::from_utf8_lossy(&c.stderr));
    let from_c = numbers(&c.stdout);

    let inputs = tmp.join("x.safetensors");
    let vitped = env!("CARGO_BIN_EXE_vitped");
    let jaad = root().join("tests/fixtures/jaad-excerpt");
    let d = Command::new(vitped)
        .args(["dataset", "--subset", "all", "--split", "test", "--jaad"])
        .arg(&jaad)
        .arg("--out")
        .arg(&inputs)
        .output()
        .unwrap();
    assert!(d.status.success(), "{}", String::from_utf8_lossy(&d.stderr));
    let r = Command::new(vitped)
        .args(["run", "--backend", "cpu", "--weights"])
        .arg(root().join("weights/bbox-only-jaad_all.safetensors"))
        .arg("--inputs")
        .arg(&inputs)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let from_cli = numbers(&r.stdout);
    assert!(from_c.len() > 100, "{} probabilities", from_c.len());
    assert_eq!(from_c.len(), from_cli.len());
    for (i, (a, b)) in from_c.iter().zip(&from_cli).enumerate() {
        assert_eq!(a, b, "window {i}: C {a}, vitped run {b}");
    }
}

/// `frame,track,probability` of every prediction Rust's `Pipeline::push`
/// makes over the excerpt (the shipped pixel model, on the CPU).
fn rust_push_rows() -> Vec<String> {
    use vitped::media::frames::FrameSource;
    use vitped::runtime::pipeline::{Pipeline, PipelineOptions};
    let model = vitped::Model::shipped_pixel().unwrap();
    let opts = PipelineOptions::default();
    let mut p = Pipeline::live(&model, &vitped::Backend::cpu(), opts, None).unwrap();
    let mut src = FrameSource::folder(&root().join("tests/fixtures/vtest-excerpt/img1")).unwrap();
    let mut rows = Vec::new();
    while let Some(f) = src.next_frame().unwrap() {
        let out = p.push(f, None).unwrap();
        for d in out.pedestrians.iter().filter(|d| d.probability.is_some()) {
            rows.push(format!(
                "{},{},{:.9}",
                out.frame,
                d.track,
                d.probability.unwrap_or_default()
            ));
        }
    }
    rows
}

#[test]
fn the_live_c_example_over_raw_frames_gives_what_rust_push_gives() {
    let tmp = common::tmp("capi-live");
    let exe = compile_c(&tmp, "live");
    // The frames as vitped decodes them, raw: another JPEG decoder (ffmpeg's)
    // may round a pixel otherwise, and the test compares bits.
    let raw = tmp.join("frames.rgb");
    let mut src = vitped::media::frames::FrameSource::folder(
        &root().join("tests/fixtures/vtest-excerpt/img1"),
    )
    .unwrap();
    let mut bytes = Vec::new();
    while let Some(f) = src.next_frame().unwrap() {
        bytes.extend_from_slice(&f.rgb);
    }
    std::fs::write(&raw, bytes).unwrap();
    let c = Command::new(&exe)
        // Files, not the shipped assets: CI's `--no-default-features` build
        // writes the same libvitped.so.
        .args([
            "768",
            "576",
            "10",
            "cpu",
            "weights/pixel-jaad_beh.safetensors",
        ])
        .args([
            "weights/nanodet-g-416.safetensors",
            "weights/movenet-lightning.safetensors",
        ])
        .stdin(std::fs::File::open(&raw).unwrap())
        .current_dir(root())
        .output()
        .unwrap();
    assert!(c.status.success(), "{}", String::from_utf8_lossy(&c.stderr));
    let text = String::from_utf8_lossy(&c.stdout);
    let from_c: Vec<String> = text
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let p: f32 = f.get(6)?.parse().ok()?;
            Some(format!("{},{},{p:.9}", f[0], f[1]))
        })
        .collect();
    let want = rust_push_rows();
    assert!(want.len() > 30, "{} predictions", want.len());
    assert_eq!(from_c, want);
    assert!(
        text.lines().any(|l| l.ends_with(',')),
        "a filling window prints no probability"
    );
}

#[test]
fn the_c_example_fails_with_vitpeds_message_and_a_status() {
    let tmp = common::tmp("capi-example-bad");
    let exe = compile_example(&tmp);
    let out = Command::new(&exe)
        .arg("no/such/model.safetensors")
        .current_dir(root())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "VITPED_STATUS_FILE: {err}");
    assert!(err.contains("no/such/model.safetensors"), "{err}");
    let bbox = root().join("weights/bbox-only-jaad_all.safetensors");
    let out = Command::new(&exe)
        .arg(&bbox)
        .args(["tests/fixtures/jaad-excerpt", "some"])
        .current_dir(root())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "VITPED_STATUS_ARGUMENT: {err}");
    assert!(err.contains("subset: must be \"all\" or \"beh\""), "{err}");
}

/// The calls themselves: NULLs, unknown names, wrong lengths and
/// non-finite values are statuses with vitped's message, never a crash.
mod calls {
    use std::ffi::{CStr, CString};
    use std::ptr::{null, null_mut};

    use vitped::capi::*;

    fn last_error() -> String {
        unsafe { CStr::from_ptr(vitped_last_error()) }
            .to_string_lossy()
            .into_owned()
    }

    fn shipped() -> *mut VitpedModel {
        let mut m = null_mut();
        assert_eq!(unsafe { vitped_model_shipped(&mut m) }, VitpedStatus::Ok);
        m
    }

    #[test]
    fn nulls_are_argument_errors() {
        let mut m = null_mut();
        assert_eq!(
            unsafe { vitped_model_load(null(), &mut m) },
            VitpedStatus::Argument
        );
        assert_eq!(last_error(), "path: is NULL");
        assert_eq!(
            unsafe { vitped_model_shipped(null_mut()) },
            VitpedStatus::Argument
        );
        let mut s = null_mut();
        let st = unsafe { vitped_session_new(null(), VitpedBackend::Cpu as i32, 8, &mut s) };
        assert_eq!(st, VitpedStatus::Argument);
        assert!(
            last_error().starts_with("model: is NULL"),
            "{}",
            last_error()
        );
        assert_eq!(unsafe { vitped_model_input_count(null()) }, 0);
        unsafe { vitped_model_free(null_mut()) };
        unsafe { vitped_session_free(null_mut()) };
    }

    #[test]
    fn the_model_names_its_inputs() {
        let m = shipped();
        assert_eq!(unsafe { vitped_model_input_count(m) }, 1);
        let (mut name, mut shape, mut rank) = (null(), null(), 0usize);
        let st = unsafe { vitped_model_input(m, 0, &mut name, &mut shape, &mut rank) };
        assert_eq!(st, VitpedStatus::Ok);
        let dims = unsafe { std::slice::from_raw_parts(shape, rank) };
        assert_eq!(unsafe { CStr::from_ptr(name) }.to_str().unwrap(), "bbox");
        assert_eq!(dims, [15, 4]);
        let st = unsafe { vitped_model_input(m, 1, &mut name, &mut shape, &mut rank) };
        assert_eq!(st, VitpedStatus::Argument);
        assert!(
            last_error().contains("past the model's 1 inputs"),
            "{}",
            last_error()
        );
        unsafe { vitped_model_free(m) };
    }

    #[test]
    fn bad_inputs_are_input_errors_naming_the_tensor() {
        let m = shipped();
        let mut s = null_mut();
        assert_eq!(
            unsafe { vitped_session_new(m, 7, 8, &mut s) },
            VitpedStatus::Argument
        );
        assert!(
            last_error().contains("not a VITPED_BACKEND_"),
            "{}",
            last_error()
        );
        let st = unsafe { vitped_session_new(m, VitpedBackend::Cpu as i32, 8, &mut s) };
        assert_eq!(st, VitpedStatus::Ok);
        let bbox = CString::new("bbox").unwrap();
        let mut data = vec![1.0f32; 3 * 15 * 4];
        let mut p = [0.0f32; 3];
        let predict = |data: &[f32], name: &CString, samples: usize, p: &mut [f32]| {
            let t = VitpedTensor {
                name: name.as_ptr(),
                data: data.as_ptr(),
                len: data.len(),
            };
            unsafe { vitped_session_predict(s, &t, 1, samples, p.as_mut_ptr()) }
        };
        assert_eq!(predict(&data, &bbox, 3, &mut p), VitpedStatus::Ok);
        assert_eq!(
            p.to_vec(),
            session_probabilities(&data, 3, vitped::Backend::cpu())
        );
        assert_eq!(predict(&data[1..], &bbox, 3, &mut p), VitpedStatus::Input);
        assert!(
            last_error().starts_with("input `bbox`: 179 values given"),
            "{}",
            last_error()
        );
        let other = CString::new("pose").unwrap();
        assert_eq!(predict(&data, &other, 3, &mut p), VitpedStatus::Input);
        assert!(
            last_error().contains("not an input of this model"),
            "{}",
            last_error()
        );
        data[70] = f32::NAN;
        assert_eq!(predict(&data, &bbox, 3, &mut p), VitpedStatus::Input);
        assert!(last_error().starts_with("sample 1: "), "{}", last_error());
        assert_eq!(predict(&data[..0], &bbox, 0, &mut p), VitpedStatus::Input);
        assert_eq!(last_error(), "the inputs hold no samples");
        unsafe { vitped_session_free(s) };
        unsafe { vitped_model_free(m) };
    }

    /// What the library's `Session` gives for `samples` box tracks.
    fn session_probabilities(data: &[f32], samples: usize, backend: vitped::Backend) -> Vec<f32> {
        let model = vitped::Model::shipped_bbox().unwrap();
        let mut s = vitped::Session::new(&model, &backend, 8, &[]).unwrap();
        let t = vitped::io::tensor::Tensor::new(vec![samples, 15, 4], data.to_vec());
        let inputs = std::collections::BTreeMap::from([("bbox".to_string(), t)]);
        s.predict(&inputs).unwrap().probability
    }

    /// C's probabilities on `backend` with `options` set by name.
    fn c_probabilities(
        data: &[f32],
        samples: usize,
        backend: VitpedBackend,
        options: &[(&str, &str)],
    ) -> Vec<f32> {
        let (m, mut o, mut s) = (shipped(), null_mut(), null_mut());
        assert_eq!(unsafe { vitped_options_new(&mut o) }, VitpedStatus::Ok);
        for (name, value) in options {
            let (n, v) = (CString::new(*name).unwrap(), CString::new(*value).unwrap());
            let st = unsafe { vitped_options_set(o, n.as_ptr(), v.as_ptr()) };
            assert_eq!(st, VitpedStatus::Ok, "{name}: {}", last_error());
        }
        let st = unsafe { vitped_session_new_with(m, backend as i32, 8, o, &mut s) };
        assert_eq!(st, VitpedStatus::Ok, "{}", last_error());
        unsafe { vitped_options_free(o) };
        let bbox = CString::new("bbox").unwrap();
        let t = VitpedTensor {
            name: bbox.as_ptr(),
            data: data.as_ptr(),
            len: data.len(),
        };
        let mut p = vec![0.0f32; samples];
        let st = unsafe { vitped_session_predict(s, &t, 1, samples, p.as_mut_ptr()) };
        assert_eq!(st, VitpedStatus::Ok, "{}", last_error());
        unsafe { vitped_session_free(s) };
        unsafe { vitped_model_free(m) };
        p
    }

    #[test]
    fn c_probabilities_are_the_sessions_with_every_option() {
        let mut rng = vitped::rng::Rng::new(4);
        let data = rng.vec_uniform(11 * 15 * 4, 30.0);
        let fast = session_probabilities(&data, 11, vitped::Backend::cpu());
        assert_eq!(c_probabilities(&data, 11, VitpedBackend::Cpu, &[]), fast);
        let options = [
            ("cpu_parts_per_thread", "1"),
            ("cpu_winograd", "false"),
            ("fold_norms", "false"),
        ];
        let mut plan = vitped::PlanOptions::default();
        for (n, v) in options {
            plan.set(n, v).unwrap();
        }
        let asked = session_probabilities(&data, 11, vitped::Backend::cpu().with_options(plan));
        assert_eq!(
            c_probabilities(&data, 11, VitpedBackend::Cpu, &options),
            asked
        );
        let reference = c_probabilities(&data, 11, VitpedBackend::Reference, &[]);
        assert_eq!(
            reference,
            session_probabilities(&data, 11, vitped::Backend::reference())
        );
        let off = reference
            .iter()
            .zip(&fast)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(off <= 1e-5, "the fast CPU is {off} from the reference");
    }

    #[test]
    fn an_unknown_option_is_an_argument_error_naming_it() {
        let mut o = null_mut();
        assert_eq!(unsafe { vitped_options_new(&mut o) }, VitpedStatus::Ok);
        let (n, v) = (
            CString::new("cpu_parts").unwrap(),
            CString::new("2").unwrap(),
        );
        assert_eq!(
            unsafe { vitped_options_set(o, n.as_ptr(), v.as_ptr()) },
            VitpedStatus::Argument
        );
        assert!(
            last_error().contains("\"cpu_parts\" is not an option"),
            "{}",
            last_error()
        );
        let n = CString::new("cpu_parts_per_thread").unwrap();
        let v = CString::new("0").unwrap();
        assert_eq!(
            unsafe { vitped_options_set(o, n.as_ptr(), v.as_ptr()) },
            VitpedStatus::Argument
        );
        assert!(
            last_error().contains("cpu_parts_per_thread"),
            "{}",
            last_error()
        );
        unsafe { vitped_options_free(o) };
    }

    #[test]
    fn the_detector_refuses_impossible_frames() {
        let mut d = null_mut();
        let st = unsafe { vitped_detector_load(null(), VitpedBackend::Cpu as i32, &mut d) };
        assert_eq!(st, VitpedStatus::Ok);
        let rgb = [0u8; 48];
        let mut n = 99usize;
        let st = unsafe { vitped_detector_detect(d, rgb.as_ptr(), 0, 16, null_mut(), 0, &mut n) };
        assert_eq!(st, VitpedStatus::Argument);
        assert!(
            last_error().contains("outside the frame limits"),
            "{}",
            last_error()
        );
        let st = unsafe { vitped_detector_detect(d, rgb.as_ptr(), 4, 4, null_mut(), 0, &mut n) };
        assert_eq!(st, VitpedStatus::Ok);
        assert_eq!(n, 0, "a black 4x4 frame holds nobody");
        unsafe { vitped_detector_free(d) };
    }
}
