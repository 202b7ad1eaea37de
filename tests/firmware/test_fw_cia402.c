/* test_fw_cia402.c - CiA 402 statusword decoding, enable/disable sequences and fault reset, through the core. */
#include <stdio.h>

#include "canopen.h"
#include "ctest.h"
#include "fw_sim.h"

CTEST_STATE;

static struct sim s;

static void test_decode(void)
{
    CHECK(cia402_decode(0x0000) == CIA402_NOT_READY);
    CHECK(cia402_decode(0x0040) == CIA402_SWITCH_ON_DISABLED);
    CHECK(cia402_decode(0x0250) == CIA402_SWITCH_ON_DISABLED); /* remote + voltage bits are don't care */
    CHECK(cia402_decode(0x0021) == CIA402_READY_TO_SWITCH_ON);
    CHECK(cia402_decode(0x0031) == CIA402_READY_TO_SWITCH_ON);
    CHECK(cia402_decode(0x0023) == CIA402_SWITCHED_ON);
    CHECK(cia402_decode(0x0027) == CIA402_OPERATION_ENABLED);
    CHECK(cia402_decode(0x1637) == CIA402_OPERATION_ENABLED);
    CHECK(cia402_decode(0x0007) == CIA402_QUICK_STOP_ACTIVE);
    CHECK(cia402_decode(0x000F) == CIA402_FAULT_REACTION_ACTIVE);
    CHECK(cia402_decode(0x0008) == CIA402_FAULT);
    CHECK(cia402_decode(0x0028) == CIA402_FAULT);
    CHECK(cia402_decode(0x0001) == CIA402_UNKNOWN);
    CHECK(cia402_enable_controlword(CIA402_SWITCH_ON_DISABLED) == 0x0006);
    CHECK(cia402_enable_controlword(CIA402_READY_TO_SWITCH_ON) == 0x0007);
    CHECK(cia402_enable_controlword(CIA402_SWITCHED_ON) == 0x000F);
    CHECK(cia402_enable_controlword(CIA402_OPERATION_ENABLED) == 0x000F);
    CHECK(cia402_enable_controlword(CIA402_QUICK_STOP_ACTIVE) == 0x0000);
    CHECK(cia402_enable_controlword(CIA402_FAULT) == 0x0000);
}

/* The controlword sequence seen by drive j from START to RUNNING. */
static void test_enable_sequence(void)
{
    CHECK(sim_init(&s) == 0);
    const double d[3] = {0.02, 0.0, 0.0};
    CHECK(sim_make_traj(&s, 1.0, d) == 0);
    /* boot: NMT Reset communication to each node, its SDO configuration, then NMT start to each node,
     * then BOOT -> IDLE with Disable voltage */
    sim_step(&s);
    int reset = 0, start = 0, sdo_before_start = 1, sdo[FW_NJ] = {0};
    for (uint32_t i = 0; i < s.out.n_frames; i++)
        if (s.out.frames[i].id == 0 && s.out.frames[i].data[0] == CO_NMT_RESET_COMMUNICATION) reset++;
    CHECK(reset == 3);
    for (int k = 0; k < 100 && s.core.state == FW_STATE_BOOT; k++) {
        sim_step(&s);
        for (uint32_t i = 0; i < s.out.n_frames; i++) {
            const struct fw_can_frame *f = &s.out.frames[i];
            if (f->id == 0 && f->data[0] == CO_NMT_START && f->data[1] >= 1 && f->data[1] <= 3) {
                start++;
                sdo_before_start &= sdo[f->data[1] - 1] > 0;
            }
            if (f->id >= 0x601 && f->id <= 0x603) sdo[f->id - 0x601]++;
            if (f->id == 0 && f->data[0] == CO_NMT_RESET_COMMUNICATION) reset++;
        }
    }
    CHECK(reset == 3 && start == 3 && sdo_before_start);
    CHECK(s.core.state == FW_STATE_IDLE);
    for (int j = 0; j < FW_NJ; j++)
        CHECK(sim_last_cw(&s, j) == 0x0000 && s.d[j].operational);
    sim_command(&s, FW_CMD_START);
    uint16_t seq[16];
    int n = 0, sdo_before_enable = 0;
    for (int k = 0; k < 20 && s.core.state != FW_STATE_RUNNING; k++) {
        sim_step(&s);
        uint16_t cw = sim_last_cw(&s, 1);
        if (n == 0 || seq[n - 1] != cw) seq[n++] = cw;
        for (uint32_t i = 0; i < s.out.n_frames; i++) /* SDO upload requests of 0x6061 / 0x6076 to node 2 */
            if (s.out.frames[i].id == 0x602 && s.out.frames[i].data[0] == 0x40 && cw == 0x0000)
                sdo_before_enable |= s.out.frames[i].data[2] == 0x60 && s.out.frames[i].data[1] == 0x61 ? 1 : 0;
    }
    CHECK(s.core.state == FW_STATE_RUNNING);
    CHECK(s.core.cmd_result == FW_CMD_OK);
    /* Disable voltage while 0x6061 and 0x6076 are read by SDO, then the CiA 402 sequence */
    CHECK(n == 4 && seq[0] == 0x0000 && seq[1] == 0x0006 && seq[2] == 0x0007 && seq[3] == 0x000F);
    CHECK(sdo_before_enable);
    for (int j = 0; j < FW_NJ; j++)
        CHECK(s.d[j].st == CIA402_OPERATION_ENABLED);
    /* second START while running is refused */
    sim_command(&s, FW_CMD_START);
    sim_step(&s);
    CHECK(s.core.cmd_result == FW_CMD_E_STATE && s.core.state == FW_STATE_RUNNING);
    /* end of the trajectory: HOLDING, then STOPPING (quick stop) and IDLE (disable voltage) */
    CHECK(sim_run_until(&s, FW_STATE_HOLDING, 1000) >= 0);
    CHECK(sim_run_until(&s, FW_STATE_STOPPING, 2000) >= 0);
    CHECK(sim_last_cw(&s, 0) == 0x0002 && sim_outputs_safe(&s));
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 100) >= 0);
    /* the drives finish their quick stop ramp (0x605A = 2: 10 ms = 5 cycles) before they reach
     * Switch on disabled by themselves; CiA 402 lets Disable voltage cut it short only for 5-8 */
    for (int k = 0; k < 5; k++)
        sim_step(&s);
    for (int j = 0; j < FW_NJ; j++) {
        CHECK(sim_last_cw(&s, j) == 0x0000);
        CHECK(s.d[j].st == CIA402_SWITCH_ON_DISABLED);
    }
    CHECK(s.core.faults == 0);
    sim_free(&s);
}

static void test_start_refusals(void)
{
    CHECK(sim_init(&s) == 0);
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 100) >= 0);
    sim_command(&s, FW_CMD_START); /* no trajectory */
    sim_step(&s);
    CHECK(s.core.cmd_result == FW_CMD_E_NO_TRAJ && s.core.state == FW_STATE_IDLE);
    const double d[3] = {0.02, 0.0, 0.0};
    CHECK(sim_make_traj(&s, 1.0, d) == 0);
    s.vision_gripper_offset[1] = 0.05; /* gripper 5 cm from the first sample */
    for (int k = 0; k < 10; k++)
        sim_step(&s);
    sim_command(&s, FW_CMD_START);
    sim_step(&s);
    CHECK(s.core.cmd_result == FW_CMD_E_START_POSE && s.core.state == FW_STATE_IDLE);
    s.vision_gripper_offset[1] = 0.0;
    s.vision_enabled = 0;
    for (int k = 0; k < 30; k++)
        sim_step(&s); /* 60 ms without vision > vision_stale_ms */
    sim_command(&s, FW_CMD_START);
    sim_step(&s);
    CHECK(s.core.cmd_result == FW_CMD_E_VISION && s.core.state == FW_STATE_IDLE);
    s.vision_enabled = 1;
    for (int k = 0; k < 10; k++)
        sim_step(&s);
    sim_command(&s, FW_CMD_START);
    sim_step(&s);
    CHECK(s.core.cmd_result == FW_CMD_OK && s.core.state == FW_STATE_ENABLING);
    /* STOP during ENABLING: back to IDLE, not a fault */
    sim_command(&s, FW_CMD_STOP);
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 100) >= 0);
    CHECK(s.core.faults == 0);
    /* unknown command code */
    s.cmd = (enum fw_cmd)9;
    s.cmd_seq++;
    sim_step(&s);
    CHECK(s.core.cmd_result == FW_CMD_E_UNKNOWN);
    sim_free(&s);
}

/* The SYNC of every cycle carries the CiA 301 counter byte when sync_counter_overflow is set:
 * 1, 2, .. overflow, 1, ..; a tick after missed ones advances it by the periods elapsed. */
static void test_sync_counter(void)
{
    fw_config_defaults(&s.cfg);
    s.cfg.sync_counter_overflow = 4;
    CHECK(sim_init_cfg(&s) == 0);
    int expect = 0, ok = 1, n = 0;
    for (int k = 0; k < 40; k++) {
        s.overruns = k == 20 ? 2 : 0;
        sim_step(&s);
        int periods = 1 + (int)s.overruns;
        for (int i = 0; i < periods; i++)
            expect = expect == 0 ? 1 : expect % 4 + 1;
        if (k == 0) expect = 1; /* the first SYNC is 1 whatever the ticks before it */
        for (uint32_t i = 0; i < s.out.n_frames; i++)
            if (s.out.frames[i].id == s.cfg.sync_cob_id) {
                ok &= s.out.frames[i].len == 1 && s.out.frames[i].data[0] == expect;
                n++;
            }
    }
    CHECK(ok && n == 40);
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 2000) >= 0 && s.core.faults == 0); /* the drives take DLC 1 */
    sim_free(&s);
    CHECK(sim_init(&s) == 0); /* default: no counter, DLC 0 */
    sim_step(&s);
    for (uint32_t i = 0; i < s.out.n_frames; i++)
        if (s.out.frames[i].id == s.cfg.sync_cob_id) CHECK(s.out.frames[i].len == 0);
    sim_free(&s);
}

/* A drive left in another mode (e.g. CSP, 0x6061 = 8) reaches Operation enabled but ignores the
 * torque target: statusword bit 12 clear. Every TPDO1 of drive 2 is delivered with bit 12 cleared. */
static void csp_drive_2(void)
{
    for (uint32_t i = 0; i < s.npending; i++)
        if (s.pending[i].id == s.cfg.joint[1].tpdo_cob_id) s.pending[i].data[1] &= (uint8_t)~0x10u;
}

/* Booted to IDLE with a 2 s gripper move of 5 cm in x stored: where each check before enable starts. */
static void start_with_a_small_move(void)
{
    CHECK(sim_init(&s) == 0);
    const double d[3] = {0.05, 0.0, 0.0};
    CHECK(sim_make_traj(&s, 2.0, d) == 0);
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 2000) >= 0);
}

static void test_drive_not_in_torque_mode(void)
{
    start_with_a_small_move();
    /* at enable: never RUNNING, no torque ever sent; the fault names the drive */
    sim_command(&s, FW_CMD_START);
    int k, torque = 0;
    for (k = 0; k < 400 && !(s.core.faults & FW_FAULT_DRIVE_MODE); k++) {
        csp_drive_2();
        sim_step(&s);
        CHECK(s.core.state != FW_STATE_RUNNING);
        for (int j = 0; j < FW_NJ; j++)
            torque |= s.core.torque[j] != 0.0;
    }
    CHECK(s.core.first_fault == FW_FAULT_DRIVE_MODE && s.core.fault_node == 2 && !torque);
    CHECK(k == 252); /* the step of FW_FAULT_ENABLE_TIMEOUT: enable_timeout_ms = 500 ms = 250 cycles after the start */
    CHECK((s.core.fault_code & 0x6F) == 0x27 && !(s.core.fault_code & 0x1000)); /* Operation enabled, bit 12 clear */
    printf("drive not in CST at enable: fault drive_mode after %d cycles, node %u, statusword 0x%04x\n", k,
           s.core.fault_node, s.core.fault_code);
    /* while RUNNING: the next cycle */
    sim_command(&s, FW_CMD_RESET_FAULTS);
    for (int i = 0; i < 10; i++)
        sim_step(&s);
    CHECK(s.core.state == FW_STATE_IDLE && s.core.faults == 0);
    sim_command(&s, FW_CMD_START);
    CHECK(sim_run_until(&s, FW_STATE_RUNNING, 500) >= 0);
    for (int i = 0; i < 20; i++)
        sim_step(&s);
    CHECK(s.core.state == FW_STATE_RUNNING && s.core.faults == 0);
    csp_drive_2();
    sim_step(&s);
    CHECK(s.core.first_fault == FW_FAULT_DRIVE_MODE && s.core.fault_node == 2 && sim_outputs_safe(&s));
    sim_free(&s);
}

/* The SDO answers of node n this tick (in the frames the sim delivers next). */
static struct fw_can_frame *sdo_answer(uint32_t node)
{
    for (uint32_t i = 0; i < s.npending; i++)
        if (s.pending[i].id == 0x580 + node) return &s.pending[i];
    return NULL;
}

/* Before enable, by SDO: 0x6061 must be 10 (CST), 0x6076 the configured rated torque; a drive that
 * does not answer aborts the check after CO_BOOT_SDO_TRIES SDO timeouts. Nothing but Disable voltage is sent. */
static void test_checks_before_enable(void)
{
    for (int variant = 0; variant < 3; variant++) {
        start_with_a_small_move();
        if (variant == 1) s.cfg.joint[0].rated_torque_mNm = 120.0; /* the drive says 100 */
        sim_command(&s, FW_CMD_START);
        int k, enabled = 0;
        for (k = 0; k < 400 && !s.core.faults && s.core.state != FW_STATE_RUNNING; k++) {
            struct fw_can_frame *a = sdo_answer(2);
            if (variant == 0 && a && a->data[1] == 0x61 && a->data[2] == 0x60) a->data[4] = 8; /* 0x6061 = CSP */
            if (variant == 2)
                while ((a = sdo_answer(3)) != NULL)
                    a->id = 0x7FF; /* node 3 has no SDO server */
            sim_step(&s);
            for (int j = 0; j < FW_NJ; j++) { /* Shutdown, Switch on, Enable operation never sent */
                uint16_t cw = sim_last_cw(&s, j);
                enabled |= cw == 0x0006 || cw == 0x0007 || cw == 0x000F;
            }
        }
        CHECK(!enabled && s.core.state == FW_STATE_FAULT);
        if (variant == 0)
            CHECK(s.core.first_fault == FW_FAULT_DRIVE_MODE && s.core.fault_node == 2 && s.core.fault_code == 8);
        if (variant == 1)
            CHECK(s.core.first_fault == FW_FAULT_DRIVE_CONFIG && s.core.fault_node == 1 && s.core.fault_code == 100);
        if (variant == 2) {
            CHECK(s.core.first_fault == FW_FAULT_DRIVE_MODE && s.core.fault_node == 3);
            /* 3 tries of the 100 ms SDO timeout (50 cycles each, the next request a cycle after the abort) */
            CHECK(s.core.fault_code == CO_SDO_ABORT_TIMEOUT && k == 153);
        }
        printf("check before enable (%s): fault %s node %u code 0x%x after %d cycles\n",
               variant == 0   ? "0x6061 = 8"
               : variant == 1 ? "0x6076 = 100 mN m, config 120"
                              : "no SDO answer",
               fw_fault_name(s.core.first_fault), s.core.fault_node, s.core.fault_code, k);
        sim_free(&s);
    }
}

/* One lost SDO answer before enable is tried again, not a fault: the drive is enabled and runs. */
static void test_check_answer_lost_once(void)
{
    start_with_a_small_move();
    sim_command(&s, FW_CMD_START);
    int lost = 0, k;
    for (k = 0; k < 400 && !s.core.faults && s.core.state != FW_STATE_RUNNING; k++) {
        struct fw_can_frame *a = sdo_answer(3);
        if (a && !lost) {
            a->id = 0x7FF; /* node 3's first answer never arrives */
            lost = 1;
        }
        sim_step(&s);
    }
    CHECK(lost && s.core.faults == 0 && s.core.state == FW_STATE_RUNNING);
    CHECK(k > 51); /* it waited for the SDO timeout (50 cycles) before the request went out again */
    printf("check before enable, one answer lost: RUNNING after %d cycles\n", k);
    sim_free(&s);
}

static void test_drive_leaves_operation(void)
{
    /* a drive dropping out of Operation enabled while running (e.g. its own quick stop) is a fault */
    CHECK(sim_init(&s) == 0);
    CHECK(sim_boot_and_run(&s) == 0);
    s.d[0].st = CIA402_SWITCHED_ON;
    s.d[0].refuse_enable = 1; /* stays out of Operation enabled */
    sim_step(&s);
    sim_step(&s);
    CHECK(s.core.first_fault == FW_FAULT_DRIVE && s.core.fault_node == 1 && sim_outputs_safe(&s));
    sim_free(&s);
    /* a drive that reboots during IDLE (boot-up message) is configured again by SDO, then gets NMT start */
    CHECK(sim_init(&s) == 0);
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 100) >= 0);
    s.d[2].operational = 0;
    struct fw_can_frame f = {0x703, 1, 0, {0}};
    s.inject[s.ninject++] = f;
    int nmt = 0, sdo = 0, sdo_first = 0;
    for (int k = 0; k < 60 && !nmt; k++) {
        sim_step(&s);
        for (uint32_t i = 0; i < s.out.n_frames; i++) {
            if (s.out.frames[i].id == 0x603) sdo++;
            if (s.out.frames[i].id == 0 && s.out.frames[i].data[0] == 1 && s.out.frames[i].data[1] == 3) {
                nmt++;
                sdo_first = sdo > 0;
            }
        }
    }
    sim_step(&s);
    CHECK(nmt == 1 && sdo_first && s.d[2].operational);
    CHECK(s.core.faults & FW_FAULT_HEARTBEAT);
    sim_free(&s);
}

int main(void)
{
    test_decode();
    test_enable_sequence();
    test_start_refusals();
    test_drive_leaves_operation();
    test_sync_counter();
    test_drive_not_in_torque_mode();
    test_checks_before_enable();
    test_check_answer_lost_once();
    return CTEST_END("test_fw_cia402");
}
