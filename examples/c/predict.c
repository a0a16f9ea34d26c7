/* A vitped model over real JAAD windows, from C: one probability per line.
 *
 *   cargo build --release --lib
 *   cc examples/c/predict.c -Iinclude -Ltarget/release -lvitped -o predict
 *   LD_LIBRARY_PATH=target/release ./predict [MODEL [JAAD [all|beh [SPLIT]]]]
 *
 * With no arguments, from the repository root: the shipped box model
 * (weights/bbox-only-jaad_all.safetensors) over the test windows of the
 * JAAD excerpt (tests/fixtures/jaad-excerpt), the same numbers as
 *   vitped dataset --jaad tests/fixtures/jaad-excerpt --subset all --split test --out x.safetensors
 *   vitped run --weights weights/bbox-only-jaad_all.safetensors --inputs x.safetensors
 */
#include <stdio.h>
#include <stdlib.h>

#include "vitped.h"

/* Prints the failed call and vitped's message; the exit status names the
 * kind of failure. */
static int fail(const char *call, enum VitpedStatus status) {
    fprintf(stderr, "predict: %s: %s\n", call, vitped_last_error());
    return (int)status;
}

int main(int argc, char **argv) {
    const char *weights = argc > 1 ? argv[1] : "weights/bbox-only-jaad_all.safetensors";
    const char *jaad = argc > 2 ? argv[2] : "tests/fixtures/jaad-excerpt";
    const char *subset = argc > 3 ? argv[3] : "all";
    const char *split = argc > 4 ? argv[4] : "test";
    VitpedModel *model = NULL;
    VitpedInputs *inputs = NULL;
    VitpedSession *session = NULL;
    VitpedTensor *tensors = NULL;
    float *probabilities = NULL;
    enum VitpedStatus s;
    int rc = 0;

    s = vitped_model_load(weights, &model);
    if (s != VITPED_STATUS_OK) return fail("vitped_model_load", s);
    s = vitped_inputs_jaad(model, jaad, subset, split, &inputs);
    if (s != VITPED_STATUS_OK) { rc = fail("vitped_inputs_jaad", s); goto done; }
    s = vitped_session_new(model, VITPED_BACKEND_CPU, 32, &session);
    if (s != VITPED_STATUS_OK) { rc = fail("vitped_session_new", s); goto done; }

    size_t count = vitped_inputs_count(inputs), samples = vitped_inputs_samples(inputs);
    tensors = calloc(count, sizeof *tensors);
    probabilities = calloc(samples, sizeof *probabilities);
    if (!tensors || !probabilities) { fprintf(stderr, "predict: out of memory\n"); rc = 1; goto done; }
    for (size_t i = 0; i < count; i++) {
        s = vitped_inputs_tensor(inputs, i, &tensors[i]);
        if (s != VITPED_STATUS_OK) { rc = fail("vitped_inputs_tensor", s); goto done; }
    }
    s = vitped_session_predict(session, tensors, count, samples, probabilities);
    if (s != VITPED_STATUS_OK) { rc = fail("vitped_session_predict", s); goto done; }
    for (size_t i = 0; i < samples; i++) printf("%.9g\n", probabilities[i]);

done:
    free(probabilities);
    free(tensors);
    vitped_session_free(session);
    vitped_inputs_free(inputs);
    vitped_model_free(model);
    return rc;
}
