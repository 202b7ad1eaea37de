/* campaign.h - one seeded campaign run: the firmware's fw_core_step against the true plant and its drives in one process, no bus. */
#ifndef CAMPAIGN_H
#define CAMPAIGN_H

#include <stdint.h>
#include <stdio.h>

#include "config.h"
#include "ffd.h"
#include "mismatch.h"
#include "plant.h"

/*
 * A run: the plant (hil/plant) integrates the truth drawn from the seed (hil/plant/mismatch.h),
 * its CiA 402 drives (hilp_bus_rx) answer the frames fw_core_step sends, each frame in either
 * direction is lost with probability frame_loss, and a camera reports the true poses through the
 * camera bias with latency, Gaussian noise and its own frame rate. The firmware keeps its
 * nominal model (cfg->robot). The chaser is released with its drift when START is given.
 * Everything runs on nominal time: the result depends on the seed and the setup only.
 */

enum { CMP_MAX_OBSTACLES = 8, CMP_MAX_DELAYED = 16 };

typedef struct {
    const struct fw_config *cfg; /* firmware configuration (nominal model in cfg->robot) */
    const uint8_t *traj;         /* validated trajectory image at cfg->rate_hz */
    uint32_t traj_count;
    double target[3]; /* scenario target pose [x, y, psi]: the final error is against it */
    int n_obstacles;
    ffd_rect obstacles[CMP_MAX_OBSTACLES];
    hilp_uncertainty uncertainty; /* truth around cfg->robot */
    hilp_config plant;            /* effects and their sizes; body, drives and drag are set per run */
    double vision_rate_hz;        /* camera frame rate */
    double vision_latency_s;      /* exposure to datagram */
    double vision_noise_m;        /* 1 sigma, per position coordinate */
    double vision_noise_rad;      /* 1 sigma, orientation */
    double frame_loss;            /* probability that a CAN frame is lost (each direction) */
    double settle_s;              /* extra simulated time after the trajectory and hold before giving up */
} cmp_setup;

typedef struct {
    uint64_t seed;
    hilp_truth truth;
    int completed;         /* the firmware finished the trajectory and its hold (back to IDLE) */
    uint32_t faults;       /* latched fault bits at the end */
    uint32_t start_result; /* fw_cmd_result of START */
    double final_error[3]; /* truth gripper pose minus target at the end of the hold, m m rad */
    double final_seen[3];  /* the same seen by the firmware's estimate */
    double rms_tracking_m; /* rms |r_g,true - r_g,ref| over RUNNING and HOLDING */
    double max_tracking_m;
    double min_clearance_m; /* links (true geometry) to the obstacles while powered */
    int collision;          /* a link touched an obstacle */
    double t_end_s;         /* nominal time since START at the end */
    long cycles;
    int plant_status; /* ffd_status of the plant (0 ok) */
} cmp_result;

/* Setup defaults: hilp_config_default, hilp_uncertainty_default, camera 50 Hz / 15 ms /
 * 0.3 mm / 0.5 mrad, frame loss 5e-4, settle 2 s (hil/disturb.py's defaults; the campaign's
 * orchestration passes hil.disturb's values explicitly). cfg, traj, target, obstacles: caller's. */
void cmp_setup_default(cmp_setup *s);

/* One run from seed. path: if not NULL, a CSV of the run every decim cycles (header first).
 * 0, or -1 on a setup error (message in err). */
int cmp_run(const cmp_setup *s, uint64_t seed, cmp_result *r, FILE *path, int decim, char *err, size_t err_cap);

#endif /* CAMPAIGN_H */
