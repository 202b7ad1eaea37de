/* fw_fly.c - flies one trajectory image with the firmware's control core against the HIL plant (fw_sim.h) and writes the firmware's telemetry CSV. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "fw_sim.h"
#include "telemetry.h"

/*
 * Usage: fw_fly TRAJ_IMAGE OUT_CSV TILT_DIRECTION_DEG
 * The run a lab operator gets from `host start` + `host log`, without a bus or a board: the core's
 * own telemetry records (every state of the run: ENABLING, RUNNING, HOLDING, STOPPING), formatted by
 * the firmware's writer functions. TILT_DIRECTION_DEG turns the plant's table-tilt force (the
 * disturbance the paper names), so repeated runs differ as the paper's six experiments do.
 */

static int fail(const char *what)
{
    fprintf(stderr, "fw_fly: %s\n", what);
    return 1;
}

int main(int argc, char **argv)
{
    if (argc != 4) return fail("usage: fw_fly TRAJ_IMAGE OUT_CSV TILT_DIRECTION_DEG");
    FILE *in = fopen(argv[1], "rb");
    if (!in) return fail("cannot open the trajectory image");
    if (fseek(in, 0, SEEK_END) != 0) return fail("cannot size the trajectory image");
    long len = ftell(in);
    if (len <= 0 || fseek(in, 0, SEEK_SET) != 0) return fail("empty trajectory image");
    uint8_t *image = malloc((size_t)len);
    if (!image || fread(image, 1, (size_t)len, in) != (size_t)len) return fail("cannot read the trajectory image");
    fclose(in);

    static struct sim s; /* large: not on the stack */
    if (sim_init(&s) != 0) return fail("sim_init failed");
    traj_header h;
    traj_status ts = traj_validate(image, (size_t)len, s.cfg.rate_hz, &h);
    if (ts != TRAJ_OK) return fail(traj_status_str(ts));
    s.traj = image;
    s.traj_len = (size_t)len;
    s.traj_count = h.count;
    s.plant_cfg.tilt_direction_rad = atof(argv[3]) * SIM_DEG;

    FILE *out = fopen(argv[2], "w");
    if (!out) return fail("cannot create the output CSV");
    char line[1024];
    int n = fw_tlm_format_header(line, sizeof line);
    if (n < 0 || fputs(line, out) == EOF) return fail("cannot write the header");
    if (sim_run_until(&s, FW_STATE_IDLE, 5000) < 0) return fail("the core did not reach IDLE");
    sim_command(&s, FW_CMD_START);
    int started = 0;
    /* The whole run: the trajectory, the hold after it, the stop; bounded by cycles, not wall time. */
    for (uint64_t i = 0; i < (uint64_t)h.count + 100000u; i++) {
        sim_step(&s);
        if (s.out.rec_valid) {
            started = 1;
            n = fw_tlm_format_record(line, sizeof line, &s.out.rec);
            if (n < 0 || fputs(line, out) == EOF) return fail("cannot write a record");
        }
        if (started && (s.core.state == FW_STATE_IDLE || s.core.state == FW_STATE_FAULT) && !s.out.rec_valid) break;
    }
    if (fclose(out) != 0) return fail("cannot close the output CSV");
    sim_free(&s);
    if (!started) return fail("the run never started");
    return s.core.state == FW_STATE_IDLE ? 0 : fail("the run ended in a fault");
}
