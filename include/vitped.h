/* vitped's C API: models, sessions, JAAD inputs and the person detector.
 * Generated from src/capi/ by cbindgen (cbindgen.toml); do not edit.
 * Link with -lvitped (target/release/libvitped.so); docs/BINDINGS.md has
 * the threading and memory rules. */

#ifndef VITPED_H
#define VITPED_H

#include <stddef.h>
#include <stdint.h>

// What a call did: `VITPED_STATUS_OK`, or which kind of failure
// (`vitped_last_error()` has the message).
typedef enum VitpedStatus {
  // Success.
  VITPED_STATUS_OK = 0,
  // A NULL pointer, a string that is not UTF-8, an unknown name or value.
  VITPED_STATUS_ARGUMENT = 1,
  // A file that cannot be read, or is not what it should be.
  VITPED_STATUS_FILE = 2,
  // Inputs of the wrong shape, non-finite values, no samples.
  VITPED_STATUS_INPUT = 3,
  // No adapter, a lost device, a plan the device cannot hold.
  VITPED_STATUS_DEVICE = 4,
  // A bug in vitped (a Rust panic, caught at the boundary).
  VITPED_STATUS_PANIC = 5,
} VitpedStatus;

// Where a call should have gone (`VITPED_BACKEND_*`, passed as `int32_t`).
typedef enum VitpedBackend {
  // A hardware GPU if there is one, else the CPU backend.
  VITPED_BACKEND_AUTO = 0,
  // The CPU backend.
  VITPED_BACKEND_CPU = 1,
  // Any wgpu adapter, software ones included; an error when there is none.
  VITPED_BACKEND_GPU = 2,
  // The reference backend: plain scalar loops, for checking a result.
  VITPED_BACKEND_REFERENCE = 3,
} VitpedBackend;

// A planned detector (opaque): `vitped_detector_load`,
// `vitped_detector_free`. One thread at a time.
typedef struct VitpedDetector VitpedDetector;

// A model's inputs for some samples (opaque): `vitped_inputs_jaad`,
// `vitped_inputs_free`.
typedef struct VitpedInputs VitpedInputs;

// A loaded model (opaque): `vitped_model_load`, `vitped_model_free`.
typedef struct VitpedModel VitpedModel;

// How plans are made: every field of `PlanOptions`, set by name.
typedef struct VitpedOptions VitpedOptions;

// A pipeline and the pedestrians of the last frame pushed.
typedef struct VitpedPipeline VitpedPipeline;

// A planned model (opaque): `vitped_session_new`, `vitped_session_free`.
// One thread at a time (docs/BINDINGS.md).
typedef struct VitpedSession VitpedSession;

// One person box in frame pixels, and its score.
typedef struct VitpedBox {
  // Left.
  float x1;
  // Top.
  float y1;
  // Right.
  float x2;
  // Bottom.
  float y2;
  // The person score (0..1).
  float score;
} VitpedBox;

// One input stream: its name, and `len` floats holding `[N, shape...]`
// row-major for N samples.
typedef struct VitpedTensor {
  // The input's name (`vitped_model_input`).
  const char *name;
  // The values, row-major.
  const float *data;
  // How many floats `data` holds.
  size_t len;
} VitpedTensor;

// One tracked pedestrian of the last frame pushed.
typedef struct VitpedPedestrian {
  // The track's id, NUL-terminated; valid until the next push.
  const char *track;
  // Left, frame pixels.
  float x1;
  // Top.
  float y1;
  // Right.
  float x2;
  // Bottom.
  float y2;
  // p(crossing), where `has_probability` is 1.
  float probability;
  // 0 while the track's window is filling.
  int32_t has_probability;
} VitpedPedestrian;

#ifdef __cplusplus
extern "C" {
#endif // __cplusplus

// The message of the last call on this thread that failed ("" when none
// has). Valid until the next failing call on this thread; do not free it.
const char *vitped_last_error(void);

// This library's version, e.g. "0.1.0". Static; do not free it.
const char *vitped_version(void);

// Loads a detector file, or the shipped NanoDet-g when `path` is NULL,
// on `backend` (`VITPED_BACKEND_*`), with `vitped detect`'s defaults
// (person score > 0.35, NMS IoU 0.6, at most 100 boxes).
//
// # Safety
// `path` is NULL or a NUL-terminated string; `out` points to storage for
// a pointer.
enum VitpedStatus vitped_detector_load(const char *path,
                                       int32_t backend,
                                       struct VitpedDetector **out);

// `vitped_detector_load` with plan `options` (NULL: the defaults).
//
// # Safety
// As `vitped_detector_load`; `options` is NULL or a live options handle.
enum VitpedStatus vitped_detector_load_with(const char *path,
                                            int32_t backend,
                                            const struct VitpedOptions *options,
                                            struct VitpedDetector **out);

// Finds people in one RGB frame (`height` rows of `width · 3` bytes, no
// padding). Writes up to `capacity` boxes, best first, into `boxes`, and
// how many were found into `*count` (more than `capacity` means some were
// left out).
//
// # Safety
// `detector` is a live detector handle; `rgb` holds `width · height · 3`
// bytes; `boxes` has room for `capacity` boxes (or is NULL with
// `capacity` 0); `count` points to writable storage.
enum VitpedStatus vitped_detector_detect(struct VitpedDetector *detector,
                                         const uint8_t *rgb,
                                         size_t width,
                                         size_t height,
                                         struct VitpedBox *boxes,
                                         size_t capacity,
                                         size_t *count);

// Frees a detector (NULL is ignored).
//
// # Safety
// `detector` is NULL or a live detector handle, not used after this call.
void vitped_detector_free(struct VitpedDetector *detector);

// The windows of a JAAD split (`subset` "all" or "beh", `split` "train",
// "val" or "test") of the annotations at `jaad`, as `model`'s inputs.
//
// # Safety
// `model` is a live model handle; the strings are NUL-terminated; `out`
// points to storage for a pointer.
enum VitpedStatus vitped_inputs_jaad(const struct VitpedModel *model,
                                     const char *jaad,
                                     const char *subset,
                                     const char *split,
                                     struct VitpedInputs **out);

// How many samples the inputs hold; 0 for NULL.
//
// # Safety
// `inputs` is NULL or a live inputs handle.
size_t vitped_inputs_samples(const struct VitpedInputs *inputs);

// How many tensors (one per model input) the inputs hold; 0 for NULL.
//
// # Safety
// `inputs` is NULL or a live inputs handle.
size_t vitped_inputs_count(const struct VitpedInputs *inputs);

// Tensor `index` into `*out`, ready for `vitped_session_predict`; its
// pointers stay valid while the inputs live.
//
// # Safety
// `inputs` is a live inputs handle; `out` points to a writable tensor.
enum VitpedStatus vitped_inputs_tensor(const struct VitpedInputs *inputs,
                                       size_t index,
                                       struct VitpedTensor *out);

// Frees inputs (NULL is ignored).
//
// # Safety
// `inputs` is NULL or a live inputs handle, not used after this call.
void vitped_inputs_free(struct VitpedInputs *inputs);

// Loads a vitped-1 model file (docs/FORMAT.md) into `*out`.
//
// # Safety
// `path` is a NUL-terminated string; `out` points to storage for a pointer.
enum VitpedStatus vitped_model_load(const char *path, struct VitpedModel **out);

// The shipped box model (`weights/bbox-only-jaad_all.safetensors`, built
// into the library) into `*out`.
//
// # Safety
// `out` points to storage for a pointer.
enum VitpedStatus vitped_model_shipped(struct VitpedModel **out);

// How many inputs (streams) the model reads; 0 for NULL.
//
// # Safety
// `model` is NULL or a live model handle.
size_t vitped_model_input_count(const struct VitpedModel *model);

// Input `index`: its name, and its per-sample shape (`rank` sizes; a
// batch of N samples is `[N, shape...]`). The pointers stay valid while
// the model lives.
//
// # Safety
// `model` is a live model handle; `name`, `shape` and `rank` point to
// writable storage.
enum VitpedStatus vitped_model_input(const struct VitpedModel *model,
                                     size_t index,
                                     const char **name,
                                     const size_t **shape,
                                     size_t *rank);

// Frees a model (NULL is ignored). Sessions made from it stay usable.
//
// # Safety
// `model` is NULL or a live model handle, not used after this call.
void vitped_model_free(struct VitpedModel *model);

// The default options into `*out`.
//
// # Safety
// `out` points to storage for a pointer.
enum VitpedStatus vitped_options_new(struct VitpedOptions **out);

// Sets option `name` (a `PlanOptions` field, e.g. "kernels",
// "cpu_parts_per_thread") to `value` as text ("tiled", "2", "true",
// "auto"); an unknown name or a value it cannot take is
// `VITPED_STATUS_ARGUMENT`, naming the option.
//
// # Safety
// `options` is a live handle; `name` and `value` are NUL-terminated.
enum VitpedStatus vitped_options_set(struct VitpedOptions *options,
                                     const char *name,
                                     const char *value);

// Frees options made by `vitped_options_new`; NULL is ignored. Sessions
// and detectors made with them keep their own copy.
//
// # Safety
// `options` is NULL or a live handle, not used again after.
void vitped_options_free(struct VitpedOptions *options);

// Makes a pipeline for a live camera over `model` (NULL: the shipped
// pixel model) on `backend` (`VITPED_BACKEND_*`) with plan `options`
// (NULL: the defaults): the detector file `detector` (NULL: the shipped
// NanoDet-g) and the tracker find the pedestrians, and the pose file
// `pose` (NULL: the shipped MoveNet) runs where the model reads pose or
// orientation.
//
// # Safety
// `model` and `options` are NULL or live handles; `detector` and `pose`
// NULL or NUL-terminated paths; `out` points to storage for a pointer.
enum VitpedStatus vitped_pipeline_new(const struct VitpedModel *model,
                                      const char *detector,
                                      const char *pose,
                                      int32_t backend,
                                      const struct VitpedOptions *options,
                                      struct VitpedPipeline **out);

// Runs one frame, `width × height` RGB bytes row by row (`rgb` holds
// `width · height · 3`), taken at `time` seconds (the camera's timestamp;
// NaN: when this call came), through every stage; `*count` is then the
// number of tracked pedestrians, read with `vitped_pipeline_pedestrian`.
// Times must grow from frame to frame.
//
// # Safety
// `pipeline` is a live handle; `rgb` holds `width · height · 3` bytes;
// `count` points to a `size_t`.
enum VitpedStatus vitped_pipeline_push(struct VitpedPipeline *pipeline,
                                       const uint8_t *rgb,
                                       size_t width,
                                       size_t height,
                                       double time,
                                       size_t *count);

// Pedestrian `index` of the last frame pushed into `*out`.
//
// # Safety
// `pipeline` is a live handle; `out` points to a `VitpedPedestrian`.
enum VitpedStatus vitped_pipeline_pedestrian(const struct VitpedPipeline *pipeline,
                                             size_t index,
                                             struct VitpedPedestrian *out);

// Frees a pipeline; NULL is ignored.
//
// # Safety
// `pipeline` is NULL or a live handle, not used again after.
void vitped_pipeline_free(struct VitpedPipeline *pipeline);

// Plans `model` for `batch` samples per run on `backend`
// (`VITPED_BACKEND_*`) into `*out`.
//
// # Safety
// `model` is a live model handle; `out` points to storage for a pointer.
enum VitpedStatus vitped_session_new(const struct VitpedModel *model,
                                     int32_t backend,
                                     size_t batch,
                                     struct VitpedSession **out);

// `vitped_session_new` with plan `options` (NULL: the defaults).
//
// # Safety
// As `vitped_session_new`; `options` is NULL or a live options handle.
enum VitpedStatus vitped_session_new_with(const struct VitpedModel *model,
                                          int32_t backend,
                                          size_t batch,
                                          const struct VitpedOptions *options,
                                          struct VitpedSession **out);

// The crossing probability of each of `samples` samples into
// `probabilities` (room for `samples` floats), `batch` samples per run.
// `inputs` holds `count` tensors, one per model input, in any order.
//
// # Safety
// `session` is a live session handle; `inputs` points to `count` tensors
// whose `data` hold `len` floats each; `probabilities` has room for
// `samples` floats.
enum VitpedStatus vitped_session_predict(struct VitpedSession *session,
                                         const struct VitpedTensor *inputs,
                                         size_t count,
                                         size_t samples,
                                         float *probabilities);

// Frees a session (NULL is ignored).
//
// # Safety
// `session` is NULL or a live session handle, not used after this call.
void vitped_session_free(struct VitpedSession *session);

#ifdef __cplusplus
}  // extern "C"
#endif  // __cplusplus

#endif  /* VITPED_H */
