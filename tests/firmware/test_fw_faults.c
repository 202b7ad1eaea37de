/* test_fw_faults.c - every fault reaction: quick stop + zero torque, reaction time in cycles, latched until reset. */
#include <stdio.h>
#include <string.h>

#include "ctest.h"
#include "fw_sim.h"

CTEST_STATE;

static struct sim s;

/* Step until the fault bit is latched with safe outputs; returns the number of
 * steps after the first one (0: the reaction is in the outputs of the first step). */
static int react(uint32_t bit, int max)
{
    for (int k = 0; k < max; k++) {
        sim_step(&s);
        if ((s.core.faults & bit) && sim_outputs_safe(&s)) return k;
    }
    return -1;
}

static void force_vision(void)
{
    s.last_vision_ns = s.tick * s.period_ns - s.vision_period_ns;
}

/* After the cause is gone: stays latched and safe, START refused, RESET clears (0x0080 edge) -> IDLE. */
static void check_latched_and_reset(uint32_t bit, const char *name)
{
    for (int k = 0; k < 100; k++) {
        sim_step(&s);
        if (!(s.core.faults & bit) || !sim_outputs_safe(&s) || s.core.state != FW_STATE_FAULT) {
            fprintf(stderr, "%s: not latched after %d cycles\n", name, k);
            CHECK(0);
            return;
        }
    }
    CHECK(1);
    sim_command(&s, FW_CMD_START);
    sim_step(&s);
    CHECK(s.core.cmd_result == FW_CMD_E_FAULTS);
    CHECK(s.core.state == FW_STATE_FAULT && sim_outputs_safe(&s));
    sim_command(&s, FW_CMD_RESET_FAULTS);
    sim_step(&s);
    CHECK(s.core.cmd_result == FW_CMD_OK);
    CHECK(s.core.state == FW_STATE_IDLE);
    CHECK(s.core.faults == 0);
    for (int j = 0; j < FW_NJ; j++)
        CHECK(sim_last_cw(&s, j) == CIA402_CW_FAULT_RESET);
    sim_step(&s);
    for (int j = 0; j < FW_NJ; j++)
        CHECK(sim_last_cw(&s, j) == CIA402_CW_DISABLE_VOLTAGE);
    CHECK(s.core.faults == 0);
}

static void report(const char *name, int cycles, const char *what)
{
    printf("fault %-16s reaction %4d cycles  (%s)\n", name, cycles, what);
}

static int setup(void)
{
    if (sim_init(&s) != 0) return -1;
    return 0;
}

static int setup_run(void)
{
    if (setup() != 0) return -1;
    int r = sim_boot_and_run(&s);
    for (int k = 0; k < 50 && r == 0; k++)
        sim_step(&s); /* well inside the run */
    return r == 0 && s.core.state == FW_STATE_RUNNING ? 0 : -1;
}

/* A frame from the bus while running: the fault (first) in the same cycle. */
static void frame_fault(struct fw_can_frame f, uint32_t bit, const char *name, const char *what)
{
    s.inject[s.ninject++] = f;
    int k = react(bit, 10);
    CHECK(k == 0 && s.core.first_fault == bit);
    report(name, k, what);
}

/* A vision fix showing the cause (*offset = value) while running: the fault (first) at that fix,
 * latched until reset after the cause is gone. */
static void vision_fault(double *offset, double value, uint32_t bit, const char *name, const char *what)
{
    CHECK(setup_run() == 0);
    *offset = value;
    force_vision();
    int k = react(bit, 10);
    CHECK(k == 0 && s.core.first_fault == bit);
    report(name, k, what);
    *offset = 0.0;
    check_latched_and_reset(bit, name);
    sim_free(&s);
}

static void test_emcy(void)
{
    CHECK(setup_run() == 0);
    /* EMCY with error code 0 ("no error") is not a fault */
    struct fw_can_frame f = {0x080 + 2, 8, 0, {0x00, 0x00, 0x00, 0, 0, 0, 0, 0}};
    s.inject[s.ninject++] = f;
    for (int k = 0; k < 5; k++)
        sim_step(&s);
    CHECK(s.core.faults == 0 && s.core.state == FW_STATE_RUNNING);
    f.data[0] = 0x10;
    f.data[1] = 0x23; /* 0x2310 continuous over-current */
    f.data[2] = 0x03;
    frame_fault(f, FW_FAULT_EMCY, "emcy", "EMCY 0x2310 from node 2, same cycle");
    CHECK(s.core.fault_node == 2 && s.core.fault_code == 0x2310);
    check_latched_and_reset(FW_FAULT_EMCY, "emcy");
    sim_free(&s);
}

static void test_heartbeat(void)
{
    CHECK(setup_run() == 0);
    /* stop drive 2's heartbeat right after one was sent */
    while (s.d[1].last_hb_ns != (s.tick - 1) * s.period_ns)
        sim_step(&s);
    uint64_t last_hb_tick = s.tick - 1;
    s.d[1].hb_enabled = 0;
    int k = react(FW_FAULT_HEARTBEAT, 400);
    int since = (int)(s.tick - 1 - last_hb_tick);
    CHECK(k > 0);
    CHECK(since == 151); /* heartbeat_timeout_ms 300 = 150 periods: the first tick beyond it */
    CHECK(s.core.fault_node == 2);
    report("heartbeat", since, "after the last heartbeat; heartbeat_timeout_ms = 300 = 150 cycles");
    s.d[1].hb_enabled = 1;
    check_latched_and_reset(FW_FAULT_HEARTBEAT, "heartbeat");
    sim_free(&s);

    /* boot-up message (drive reset) while running: immediate */
    CHECK(setup_run() == 0);
    struct fw_can_frame f = {0x700 + 3, 1, 0, {0x00, 0, 0, 0, 0, 0, 0, 0}};
    frame_fault(f, FW_FAULT_HEARTBEAT, "heartbeat-bootup", "boot-up / non-operational heartbeat, same cycle");
    CHECK(s.core.fault_node == 3 && s.core.fault_code == 0);
    check_latched_and_reset(FW_FAULT_HEARTBEAT, "heartbeat-bootup");
    sim_free(&s);
}

static void test_can_bus(void)
{
    CHECK(setup_run() == 0);
    /* error warning only: no fault */
    struct fw_can_frame f = {FW_CAN_ERR_CRTL, 8, FW_CAN_ERROR, {0, 0x04, 0, 0, 0, 0, 0, 0}};
    s.inject[s.ninject++] = f;
    for (int k = 0; k < 3; k++)
        sim_step(&s);
    CHECK(s.core.faults == 0);
    f.data[1] = FW_CAN_ERR_CRTL_TX_PASSIVE;
    frame_fault(f, FW_FAULT_CAN_BUS, "can_bus-passive", "error frame CRTL TX_PASSIVE, same cycle");
    check_latched_and_reset(FW_FAULT_CAN_BUS, "can passive");
    sim_free(&s);

    CHECK(setup_run() == 0);
    struct fw_can_frame b = {FW_CAN_ERR_BUSOFF, 8, FW_CAN_ERROR, {0}};
    frame_fault(b, FW_FAULT_CAN_BUS, "can_bus-off", "error frame BUSOFF, same cycle");
    check_latched_and_reset(FW_FAULT_CAN_BUS, "can busoff");
    sim_free(&s);
}

static void test_tpdo(void)
{
    CHECK(setup_run() == 0);
    s.d[0].tpdo_enabled = 0; /* the TPDO answering the last SYNC is still delivered in the next step */
    int k = react(FW_FAULT_TPDO, 20);
    CHECK(k == 4); /* ticks without TPDO: k = 1..4; fault when missed > tpdo_max_missed_cycles = 3 */
    CHECK(s.core.fault_node == 1);
    report("tpdo", k, "cycles without TPDO (tpdo_max_missed_cycles = 3)");
    s.d[0].tpdo_enabled = 1;
    check_latched_and_reset(FW_FAULT_TPDO, "tpdo");
    sim_free(&s);
}

static void test_vision(void)
{
    CHECK(setup_run() == 0);
    while (s.last_vision_ns != (s.tick - 1) * s.period_ns)
        sim_step(&s);
    uint64_t last = s.tick - 1;
    s.vision_enabled = 0;
    /* 150 ms of dropout: the pose is propagated from encoders + zero momentum, no fault */
    double worst = 0.0;
    for (int k = 0; k < 75; k++) {
        sim_step(&s);
        double g[3];
        ffd_gripper_pose(&s.p, s.q, g);
        double e = hypot(g[0] - s.core.est.gripper[0], g[1] - s.core.est.gripper[1]);
        if (e > worst) worst = e;
    }
    CHECK(s.core.faults == 0 && s.core.state == FW_STATE_RUNNING);
    CHECK(worst < 1e-3);
    printf("vision dropout 150 ms: propagated gripper pose within %.3g mm of the truth\n", worst * 1e3);
    int k = react(FW_FAULT_VISION, 200);
    int since = (int)(s.tick - 1 - last);
    CHECK(k > 0 && since == 101); /* vision_timeout_ms 200: first tick with age > 200 ms */
    report("vision", since, "after the last datagram; vision_timeout_ms = 200 = 100 cycles");
    s.vision_enabled = 1;
    check_latched_and_reset(FW_FAULT_VISION, "vision");
    sim_free(&s);

    /* corrupted datagrams arriving every cycle are rejected, counted, and do not keep vision alive */
    CHECK(setup_run() == 0);
    uint32_t bad0 = s.core.vision_bad;
    struct fw_vision_sample v = {s.vision_seq + 100, 0xFFFFFFFFull, {1, 0.5, 0}, {0.2, 0.7, 0}};
    fw_vision_encode(&v, s.inject_dgram.data);
    s.inject_dgram.data[40] ^= 0x80; /* bit flip: CRC mismatch */
    s.inject_dgram.len = FW_VISION_LEN;
    s.inject_dgram_on = 1;
    s.vision_enabled = 0;
    k = react(FW_FAULT_VISION, 200);
    CHECK(k >= 95 && k <= 101);
    CHECK(s.core.vision_bad == bad0 + (uint32_t)k + 1);
    sim_free(&s);
}

static void test_vision_rejects(void)
{
    /* unit-level: each rejection rule of docs/can.md section 9 through the core */
    CHECK(setup() == 0);
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 2000) >= 0);
    s.vision_enabled = 0;
    uint32_t seq0 = s.core.vision_rx.seq, bad0 = s.core.vision_bad;
    uint64_t ts0 = s.core.vision_rx.ts_us;
    struct fw_vision_sample v = {seq0 + 1, ts0 + 10000, {1.0, 0.55, -1.5}, {0.2, 0.7, 0.0}};
    uint8_t good[FW_VISION_LEN];
    fw_vision_encode(&v, good);
    struct fw_dgram dg[5];
    for (int i = 0; i < 5; i++) {
        memcpy(dg[i].data, good, FW_VISION_LEN);
        dg[i].len = FW_VISION_LEN;
    }
    dg[0].data[30] ^= 1; /* CRC mismatch */
    dg[1].len = 75;      /* wrong length */
    struct fw_vision_sample old = v;
    old.seq = seq0; /* not newer */
    fw_vision_encode(&old, dg[2].data);
    struct fw_vision_sample frozen = v;
    frozen.seq = seq0 + 2;
    frozen.timestamp_us = ts0; /* timestamp does not advance */
    fw_vision_encode(&frozen, dg[3].data);
    /* dg[4] is the good one */
    sim_step(&s);
    memcpy(s.in.dgrams, dg, sizeof dg);
    /* deliver through a raw step: build inputs by hand */
    struct fw_in in = s.in;
    in.now_ns = s.tick * s.period_ns;
    in.n_frames = 0;
    in.n_dgrams = 4;
    memcpy(in.dgrams, dg, sizeof(struct fw_dgram) * 4);
    fw_core_step(&s.core, &in, &s.out);
    CHECK(s.core.vision_bad == bad0 + 4);
    CHECK(s.core.vision_rx.seq == seq0);
    in.now_ns += s.period_ns;
    in.n_dgrams = 1;
    in.dgrams[0] = dg[4];
    fw_core_step(&s.core, &in, &s.out);
    CHECK(s.core.vision_bad == bad0 + 4);
    CHECK(s.core.vision_rx.seq == seq0 + 1);
    CHECK_NEAR(s.core.est.gripper[1], 0.55, 0);
    sim_free(&s);
}

static void test_nonfinite(void)
{
    /* The whole scene seen at x = 1e308: finite on the wire and consistent
     * with the encoders, but g_c * error overflows in eq. (23). */
    vision_fault(&s.vision_scene_offset[0], 1e308, FW_FAULT_NONFINITE, "nonfinite", "overflow in eq. (23), same cycle");
}

static void test_singular(void)
{
    CHECK(setup() == 0);
    s.cfg.jd_cond_max = 10.0; /* cond(J_D) = 10.5 at the paper's start configuration */
    const double d[3] = {0.05, 0.03, 0.0};
    CHECK(sim_make_traj(&s, 3.0, d) == 0);
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 2000) >= 0);
    sim_command(&s, FW_CMD_START);
    int k, torque_seen = 0, first_tracking = -1;
    for (k = 0; k < 100; k++) {
        int all_enabled = 1;
        for (int j = 0; j < FW_NJ; j++)
            all_enabled &= s.d[j].st == CIA402_OPERATION_ENABLED;
        sim_step(&s);
        for (uint32_t i = 0; i < s.out.n_frames; i++)
            if (s.out.frames[i].id >= 0x201 && s.out.frames[i].id <= 0x203)
                torque_seen |= s.out.frames[i].data[2] | s.out.frames[i].data[3];
        if (all_enabled && first_tracking < 0) first_tracking = k;
        if (s.core.faults & FW_FAULT_SINGULAR) break;
    }
    CHECK(s.core.first_fault == FW_FAULT_SINGULAR && sim_outputs_safe(&s));
    CHECK(torque_seen == 0);
    CHECK(k == first_tracking);
    report("singular", k - first_tracking, "cond(J_D) > jd_cond_max in the first eq. (23) cycle");
    CHECK(s.core.fault_code == 10);
    check_latched_and_reset(FW_FAULT_SINGULAR, "singular");
    sim_free(&s);
}

static void test_joint_position(void)
{
    double q0[6];
    paper_initial_q(q0);
    CHECK(sim_init(&s) == 0);
    s.cfg.joint[0].max_rad = q0[3] + 0.02;
    CHECK(sim_init_cfg(&s) == 0);
    CHECK(sim_boot_and_run(&s) == 0);
    for (int k = 0; k < 20; k++)
        sim_step(&s);
    s.q[3] = q0[3] + 0.021;
    int k = react(FW_FAULT_JOINT_POSITION, 10);
    CHECK(k == 1 && s.core.first_fault == FW_FAULT_JOINT_POSITION && s.core.fault_code == 1);
    report("joint_position", k - 1, "after the TPDO carrying theta1 > joint1_max_rad");
    s.q[3] = q0[3];
    check_latched_and_reset(FW_FAULT_JOINT_POSITION, "joint position");
    sim_free(&s);
}

static void test_joint_velocity(void)
{
    CHECK(setup_run() == 0);
    s.qd[4] = 1.3; /* theta2 rate > joint2_rate_max_rad_s = 1.0 */
    int k = react(FW_FAULT_JOINT_VELOCITY, 10);
    CHECK(k == 1 && s.core.first_fault == FW_FAULT_JOINT_VELOCITY && s.core.fault_code == 2);
    report("joint_velocity", k - 1, "after the TPDO carrying |dtheta2| > joint2_rate_max_rad_s");
    s.qd[4] = 0.0;
    for (int j = 0; j < 6; j++)
        s.qd[j] = 0.0;
    check_latched_and_reset(FW_FAULT_JOINT_VELOCITY, "joint velocity");
    sim_free(&s);
}

static void test_torque(void)
{
    CHECK(sim_init(&s) == 0);
    s.cfg.torque_saturation_max_cycles = 20;
    s.cfg.joint[0].torque_max_Nm = 0.3;
    s.cfg.joint[0].integral_max_Nm = 0.3;
    CHECK(sim_init_cfg(&s) == 0);
    CHECK(sim_boot_and_run(&s) == 0);
    s.d[0].blocked = 1; /* joint 1 mechanically blocked: its PID saturates */
    int first_sat = -1, k;
    for (k = 0; k < 3000; k++) {
        sim_step(&s);
        if (first_sat < 0 && fabs(s.core.torque[0]) >= 0.3) first_sat = k;
        if (s.core.faults) break;
    }
    CHECK(s.core.first_fault == FW_FAULT_TORQUE && sim_outputs_safe(&s));
    CHECK(first_sat >= 0 && k - first_sat == 20);
    report("torque", k - first_sat, "saturated cycles beyond torque_saturation_max_cycles = 20");
    s.d[0].blocked = 0;
    check_latched_and_reset(FW_FAULT_TORQUE, "torque");
    sim_free(&s);
}

static void test_tracking(void)
{
    /* arm seen 15 cm off the reference, consistent with its encoders */
    vision_fault(&s.vision_scene_offset[0], 0.15, FW_FAULT_TRACKING, "tracking",
                 "gripper error > tracking_pos_max_m, same cycle");

    /* joint tracking: theta_set - theta beyond joint track_max_rad */
    CHECK(sim_init(&s) == 0);
    s.cfg.joint[2].track_max_rad = 0.01;
    CHECK(sim_init_cfg(&s) == 0);
    CHECK(sim_boot_and_run(&s) == 0);
    s.d[2].blocked = 1;
    for (int k = 0; k < 3000 && !s.core.faults; k++)
        sim_step(&s);
    CHECK(s.core.first_fault == FW_FAULT_TRACKING && s.core.fault_code == 3 && sim_outputs_safe(&s));
    sim_free(&s);
}

static void test_encoder(void)
{
    /* The seen gripper off the forward kinematics of the encoders (from the
     * seen chaser pose) by more than encoder_vision_max_m: fault at that fix. */
    vision_fault(&s.vision_gripper_offset[1], 0.012, FW_FAULT_ENCODER, "encoder",
                 "vision gripper 12 mm off FK(encoders), same cycle as the fix");

    /* Below the limit (vision noise, latency) nothing happens. */
    CHECK(setup_run() == 0);
    s.vision_gripper_offset[0] = 0.008;
    for (int i = 0; i < 200; i++)
        sim_step(&s);
    CHECK(s.core.faults == 0 && s.core.state == FW_STATE_RUNNING);
    CHECK(s.core.encoder_vision_err[0] > 0.007 && s.core.encoder_vision_err[0] < 0.009);
    s.vision_gripper_offset[0] = 0.0;
    sim_free(&s);

    /* A stuck encoder (joint 2 repeats its last position): eq. (23) keeps
     * tracking the vision pose while the arm strays; the check stops it. */
    CHECK(setup_run() == 0);
    for (int i = 0; i < 20; i++)
        sim_step(&s);
    s.d[1].stuck = 1;
    int k = react(FW_FAULT_ENCODER, 3000);
    CHECK(k > 0 && s.core.first_fault == FW_FAULT_ENCODER);
    report("encoder-stuck", k, "joint 2 encoder stuck on a moving arm, until the mismatch passes 10 mm");
    double g[3];
    ffd_gripper_pose(&s.p, s.q, g);
    printf("encoder stuck: arm stopped with the gripper %.1f mm off FK(encoders)\n",
           s.core.encoder_vision_err[0] * 1e3);
    s.d[1].stuck = 0;
    sim_free(&s);
}

static void test_signal(void)
{
    CHECK(setup_run() == 0);
    s.signal = 1;
    int k = react(FW_FAULT_SIGNAL, 5);
    CHECK(k == 0 && s.core.state == FW_STATE_SHUTDOWN);
    report("signal", k, "SIGTERM/SIGINT flag, same cycle");
    int n, quick_stops = sim_last_cw(&s, 0) == CIA402_CW_QUICK_STOP;
    for (n = 1; n < 1000 && !s.out.exit_now; n++) {
        sim_step(&s);
        if (!s.out.exit_now) CHECK(sim_outputs_safe(&s));
        quick_stops += sim_last_cw(&s, 0) == CIA402_CW_QUICK_STOP;
    }
    CHECK(s.out.exit_now);
    CHECK(quick_stops >= (int)s.cfg.shutdown_cycles); /* at least shutdown_cycles quick stops, then 0x0000 */
    /* last cycle: disable voltage, zero torque, NMT Reset communication to each drive */
    int nmt = 0;
    for (uint32_t i = 0; i < s.out.n_frames; i++)
        if (s.out.frames[i].id == 0 && s.out.frames[i].data[0] == CO_NMT_RESET_COMMUNICATION) nmt++;
    CHECK(nmt == 3);
    for (int j = 0; j < FW_NJ; j++) {
        CHECK(sim_last_cw(&s, j) == CIA402_CW_DISABLE_VOLTAGE);
        CHECK(s.d[j].st != CIA402_OPERATION_ENABLED);
        CHECK(!s.d[j].operational);
    }
    printf("signal: motors safe and exit after %d cycles, %d quick stops (shutdown_cycles = %u)\n", n, quick_stops,
           s.cfg.shutdown_cycles);

    /* Restart after 1 s with the firmware gone: the drives' heartbeat consumers (300 ms) saw no
     * loss after Reset communication, so a new firmware boots them to IDLE and runs. */
    s.tick += 500;
    s.signal = 0;
    CHECK(fw_core_init(&s.core, &s.cfg, &s.p) == 0);
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 2000) >= 0);
    for (int i = 0; i < 20; i++)
        sim_step(&s);
    CHECK(s.core.state == FW_STATE_IDLE && s.core.faults == 0);
    for (int j = 0; j < FW_NJ; j++)
        CHECK(s.d[j].st == CIA402_SWITCH_ON_DISABLED);
    sim_command(&s, FW_CMD_START);
    CHECK(sim_run_until(&s, FW_STATE_RUNNING, 500) >= 0);
    sim_free(&s);
}

/* STOPPING ends the quick stop per 0x605A before Disable voltage: no 0x0000 while a drive is in
 * Quick stop active (the drive model ramps for 10 ms = 5 cycles, then Switch on disabled). */
static void test_stop_waits_for_quick_stop(void)
{
    CHECK(setup_run() == 0);
    sim_command(&s, FW_CMD_STOP);
    int saw_qsa = 0, disable_in_qsa = 0;
    for (int k = 0; k < 100 && (k == 0 || s.core.state == FW_STATE_STOPPING); k++) {
        int qsa[FW_NJ];
        for (int j = 0; j < FW_NJ; j++)
            qsa[j] = s.d[j].st == CIA402_QUICK_STOP_ACTIVE; /* what the core sees now */
        sim_step(&s);
        for (int j = 0; j < FW_NJ; j++) {
            saw_qsa |= qsa[j];
            disable_in_qsa |= qsa[j] && sim_last_cw(&s, j) == CIA402_CW_DISABLE_VOLTAGE;
        }
    }
    CHECK(saw_qsa && !disable_in_qsa);
    CHECK(s.core.state == FW_STATE_IDLE && s.core.faults == 0);
    for (int j = 0; j < FW_NJ; j++)
        CHECK(s.d[j].st == CIA402_SWITCH_ON_DISABLED);
    sim_free(&s);
}

/* A drive that is in Fault while the firmware is IDLE (e.g. it faulted while the firmware was down):
 * latched with its node and error code, start refused; the reset edge brings it back. A reset in
 * IDLE sends the edge too. */
static void test_drive_fault_in_idle(void)
{
    CHECK(setup() == 0);
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 2000) >= 0);
    sim_command(&s, FW_CMD_RESET_FAULTS);
    sim_step(&s);
    CHECK(s.core.cmd_result == FW_CMD_OK && s.core.state == FW_STATE_IDLE);
    for (int j = 0; j < FW_NJ; j++)
        CHECK(sim_last_cw(&s, j) == CIA402_CW_FAULT_RESET);
    for (int k = 0; k < 5; k++)
        sim_step(&s);
    s.d[1].st = CIA402_FAULT;
    int k = react(FW_FAULT_DRIVE, 10);
    CHECK(k >= 0 && s.core.first_fault == FW_FAULT_DRIVE && s.core.fault_node == 2);
    CHECK(s.core.fault_code == 0x0218); /* no EMCY seen: the statusword (Fault, voltage enabled, remote) */
    report("drive-idle", k, "drive in Fault while IDLE, after its TPDO");
    sim_command(&s, FW_CMD_START);
    sim_step(&s);
    CHECK(s.core.cmd_result == FW_CMD_E_FAULTS);
    check_latched_and_reset(FW_FAULT_DRIVE, "drive-idle");
    for (int k2 = 0; k2 < 10; k2++)
        sim_step(&s);
    CHECK(s.d[1].st == CIA402_SWITCH_ON_DISABLED && s.core.state == FW_STATE_IDLE && s.core.faults == 0);
    sim_free(&s);
}

static void test_drive_fault(void)
{
    CHECK(setup_run() == 0);
    s.d[2].st = CIA402_FAULT;
    int k = react(FW_FAULT_DRIVE, 10);
    /* the drive's statusword: Fault (0x0008) with bit 4 voltage enabled and bit 9 remote, as the C
     * drive model (and a real CiA 402 drive under CANopen control) reports it */
    CHECK(k == 1 && s.core.fault_node == 3 && s.core.fault_code == 0x0218);
    report("drive", k - 1, "after the TPDO whose statusword shows Fault");
    check_latched_and_reset(FW_FAULT_DRIVE, "drive");
    CHECK(s.d[2].st == CIA402_SWITCH_ON_DISABLED); /* the 0x0080 edge cleared the drive's fault */
    sim_free(&s);
}

static void test_enable_timeout(void)
{
    CHECK(setup() == 0);
    const double d[3] = {0.05, 0.0, 0.0};
    CHECK(sim_make_traj(&s, 2.0, d) == 0);
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 2000) >= 0);
    s.d[1].refuse_enable = 1;
    sim_command(&s, FW_CMD_START);
    int k = react(FW_FAULT_ENABLE_TIMEOUT, 400);
    CHECK(k == 251); /* enable_timeout_ms 500 = 250 cycles */
    report("enable_timeout", k, "after the start command; enable_timeout_ms = 500 = 250 cycles");
    s.d[1].refuse_enable = 0;
    check_latched_and_reset(FW_FAULT_ENABLE_TIMEOUT, "enable timeout");
    sim_free(&s);
}

static void test_can_tx(void)
{
    CHECK(setup_run() == 0);
    s.tx_failed = 2;
    int k = react(FW_FAULT_CAN_TX, 5);
    CHECK(k == 0 && s.core.fault_code == 2);
    report("can_tx", k, "frames refused by the socket in the previous cycle");
    s.tx_failed = 0;
    check_latched_and_reset(FW_FAULT_CAN_TX, "can tx");
    sim_free(&s);
}

static void test_overrun(void)
{
    CHECK(setup_run() == 0);
    /* a late tick advances the reference by the elapsed periods (it stays on time) */
    uint32_t before = s.core.sample;
    s.overruns = 2;
    sim_step(&s);
    CHECK(s.core.sample == before + 3 && s.core.step_ticks == 3);
    CHECK_NEAR(s.core.step_dt, 0.006, 1e-15);
    s.overruns = 0;
    sim_step(&s);
    CHECK(s.core.sample == before + 4 && s.core.faults == 0);
    s.overruns = 1; /* one missed tick before every tick */
    int k = react(FW_FAULT_OVERRUN, 20);
    CHECK(k == 5); /* overrun_max_consecutive = 5: the 6th late tick */
    CHECK(s.core.overruns == 8);
    report("overrun", k, "late ticks in a row beyond overrun_max_consecutive = 5");
    s.overruns = 0;
    check_latched_and_reset(FW_FAULT_OVERRUN, "overrun");
    sim_free(&s);
}

static void test_boot_timeout(void)
{
    CHECK(setup() == 0);
    s.d[0].hb_enabled = 0; /* drive 1 never shows up */
    int k = react(FW_FAULT_HEARTBEAT, 2000);
    CHECK(k == 1501); /* boot_timeout_ms 3000 = 1500 cycles */
    report("boot-heartbeat", k, "boot_timeout_ms = 3000 = 1500 cycles without drive 1");
    sim_free(&s);
}

static void test_emergency_frames(void)
{
    CHECK(setup_run() == 0);
    fw_core_emergency_frames(&s.core, &s.out);
    CHECK(sim_outputs_safe(&s));
    for (int j = 0; j < FW_NJ; j++)
        CHECK(sim_last_cw(&s, j) == CIA402_CW_QUICK_STOP);
    int nmt = 0;
    for (uint32_t i = 0; i < s.out.n_frames; i++)
        nmt += s.out.frames[i].id == 0 && s.out.frames[i].data[0] == CO_NMT_PRE_OPERATIONAL;
    CHECK(nmt == 3);
    sim_free(&s);
}

static void test_idle_faults_and_stop(void)
{
    /* faults are supervised in IDLE too (drives unpowered): EMCY latches and blocks START */
    CHECK(setup() == 0);
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 2000) >= 0);
    struct fw_can_frame f = {0x081, 8, 0, {0x00, 0x50, 0x01, 0, 0, 0, 0, 0}};
    s.inject[s.ninject++] = f;
    CHECK(react(FW_FAULT_EMCY, 3) == 0);
    sim_free(&s);
    /* an ordinary stop command is not a fault: quick stop, then IDLE */
    CHECK(setup_run() == 0);
    sim_command(&s, FW_CMD_STOP);
    sim_step(&s);
    CHECK(s.core.state == FW_STATE_STOPPING && sim_outputs_safe(&s));
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 100) >= 0);
    CHECK(s.core.faults == 0);
    /* Switch on disabled once the drives' quick stop ramp (0x605A = 2, 10 ms = 5 cycles) is done */
    for (int k = 0; k < 5; k++)
        sim_step(&s);
    for (int j = 0; j < FW_NJ; j++)
        CHECK(s.d[j].st == CIA402_SWITCH_ON_DISABLED);
    sim_free(&s);
}

int main(void)
{
    test_emcy();
    test_heartbeat();
    test_can_bus();
    test_tpdo();
    test_vision();
    test_vision_rejects();
    test_nonfinite();
    test_singular();
    test_joint_position();
    test_joint_velocity();
    test_torque();
    test_tracking();
    test_encoder();
    test_signal();
    test_stop_waits_for_quick_stop();
    test_drive_fault_in_idle();
    test_drive_fault();
    test_enable_timeout();
    test_can_tx();
    test_overrun();
    test_boot_timeout();
    test_idle_faults_and_stop();
    test_emergency_frames();
    return CTEST_END("test_fw_faults");
}
