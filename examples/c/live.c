/* The pipeline over a live camera, from C: raw RGB frames on stdin, each
 * tracked pedestrian's crossing probability per frame on stdout.
 *
 *   cargo build --release --lib
 *   cc examples/c/live.c -Iinclude -Ltarget/release -lvitped -o live
 *   ffmpeg -loglevel error -i INPUT -f rawvideo -pix_fmt rgb24 - \
 *       | LD_LIBRARY_PATH=target/release ./live WIDTH HEIGHT FPS [cpu|gpu|auto [MODEL DETECTOR POSE]]
 *
 * INPUT is a video file, a camera (-f v4l2 -i /dev/video0) or a stream
 * (udp://127.0.0.1:23000). FPS times the frames (frame k at k/FPS s); 0:
 * each frame is timed when it arrives (a live camera). One line per
 * pedestrian and frame:
 * `frame,track,x1,y1,x2,y2,probability`, the probability empty while the
 * track's window fills. The shipped pixel model, detector and pose
 * estimator (or the three files given) and the tracker run on the CPU
 * backend unless told.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vitped.h"

static int fail(const char *call, enum VitpedStatus status) {
    fprintf(stderr, "live: %s: %s\n", call, vitped_last_error());
    return (int)status;
}

static int backend_named(const char *name) {
    if (strcmp(name, "gpu") == 0) return VITPED_BACKEND_GPU;
    if (strcmp(name, "auto") == 0) return VITPED_BACKEND_AUTO;
    return VITPED_BACKEND_CPU;
}

/* Prints the pedestrians of the frame just pushed. */
static int print_frame(VitpedPipeline *p, size_t frame, size_t count) {
    for (size_t i = 0; i < count; i++) {
        VitpedPedestrian d;
        enum VitpedStatus s = vitped_pipeline_pedestrian(p, i, &d);
        if (s != VITPED_STATUS_OK) return fail("vitped_pipeline_pedestrian", s);
        printf("%zu,%s,%.2f,%.2f,%.2f,%.2f,", frame, d.track, d.x1, d.y1, d.x2, d.y2);
        if (d.has_probability) printf("%.9g", d.probability);
        printf("\n");
    }
    fflush(stdout);
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 4) {
        fprintf(stderr, "usage: live WIDTH HEIGHT FPS [cpu|gpu|auto [MODEL DETECTOR POSE]] < raw rgb24 frames\n");
        return 2;
    }
    size_t width = strtoul(argv[1], NULL, 10), height = strtoul(argv[2], NULL, 10);
    double fps = strtod(argv[3], NULL);
    int backend = backend_named(argc > 4 ? argv[4] : "cpu");
    if (!(fps >= 0.0 && fps <= 1000.0)) {
        fprintf(stderr, "live: FPS must be 0 (time frames as they arrive) to 1000\n");
        return 2;
    }
    if (width == 0 || height == 0 || width > 16384 || height > 16384) {
        fprintf(stderr, "live: WIDTH and HEIGHT must be 1 to 16384\n");
        return 2;
    }
    size_t bytes = width * height * 3;
    unsigned char *rgb = malloc(bytes);
    if (!rgb) { fprintf(stderr, "live: out of memory\n"); return 1; }
    VitpedPipeline *p = NULL;
    VitpedModel *model = NULL;
    enum VitpedStatus s;
    int rc = 0;
    const char *detector = argc > 7 ? argv[6] : NULL, *pose = argc > 7 ? argv[7] : NULL;
    if (argc > 7) {
        s = vitped_model_load(argv[5], &model);
        if (s != VITPED_STATUS_OK) { rc = fail("vitped_model_load", s); goto done; }
    }
    s = vitped_pipeline_new(model, detector, pose, backend, NULL, &p);
    if (s != VITPED_STATUS_OK) { rc = fail("vitped_pipeline_new", s); goto done; }
    for (size_t frame = 1; fread(rgb, 1, bytes, stdin) == bytes; frame++) {
        size_t count = 0;
        double t = fps > 0.0 ? (double)(frame - 1) / fps : NAN;
        s = vitped_pipeline_push(p, rgb, width, height, t, &count);
        if (s != VITPED_STATUS_OK) { rc = fail("vitped_pipeline_push", s); goto done; }
        if ((rc = print_frame(p, frame, count)) != 0) goto done;
    }
done:
    vitped_pipeline_free(p);
    vitped_model_free(model);
    free(rgb);
    return rc;
}
