/* test_fw_boot.c - the firmware's boot-up (boot.h, dcf.h): DCF reading, the shipped EDS against the firmware's layout, and the boot-up flown against the C drive model. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "boot.h"
#include "ctest.h"
#include "dcf.h"
#include "fw_sim.h"

CTEST_STATE;

static struct sim s;
static const char *EDS_PATH = "drives/ovf-drive.eds";

static char *read_file(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    char *buf = malloc(1 << 20);
    size_t n = buf ? fread(buf, 1, (1 << 20) - 1, f) : 0;
    fclose(f);
    if (buf) buf[n] = 0;
    return buf;
}

/* text with line `add` inserted after the line `after` (a section name). */
static char *insert_after(const char *text, const char *after, const char *add)
{
    const char *at = strstr(text, after);
    if (!at) return NULL;
    at += strlen(after);
    while (*at && *at != '\n')
        at++;
    if (*at) at++;
    size_t head = (size_t)(at - text), n = strlen(text) + strlen(add) + 2;
    char *out = malloc(n);
    if (!out) return NULL;
    memcpy(out, text, head);
    snprintf(out + head, n - head, "%s\n%s", add, at);
    return out;
}

static void test_dcf_reader(void)
{
    struct co_dcf d;
    char err[160];
    const char *text =
        "[DeviceInfo]\nVendorNumber=0x4F5646\n"
        "[1017]\nParameterName=Producer heartbeat time\nDataType=0x0006\nAccessType=rw\n"
        "DefaultValue=100\nParameterValue=50 ; commissioned\n"
        "[1018]\nObjectType=0x9\nSubNumber=2\n[1018sub1]\nDataType=0x0007\nAccessType=ro\nDefaultValue=1\n"
        "[1800sub1]\nDataType=0x0007\nAccessType=rw\nDefaultValue=$NODEID+0x180\n"
        "[1A00]\nObjectType=0x9\n[1A00sub0]\nDataType=0x0005\nAccessType=rw\nDefaultValue=2\n"
        "[605A]\nDataType=0x0003\nAccessType=rw\nDefaultValue=-1\n"
        "[6060]\nDataType=0x0002\nAccessType=rw\nDefaultValue=0\n"
        "[1016sub1]\nDataType=0x0007\nAccessType=rw\nDefaultValue=0x007F012C\n";
    CHECK(co_dcf_parse(&d, text, 3, err, sizeof err) == 0);
    CHECK(d.n == 5); /* 0x1018 is read-only, 0x6060 the firmware's own; headers carry no value */
    const struct co_dcf_entry *e = co_dcf_find(&d, 0x1017, 0);
    CHECK(e && e->value == 50 && e->size == 2); /* ParameterValue over DefaultValue */
    e = co_dcf_find(&d, 0x1800, 1);
    CHECK(e && e->value == 0x183 && e->size == 4);
    e = co_dcf_find(&d, 0x605A, 0);
    CHECK(e && e->value == 0xFFFFFFFFu && e->size == 2);
    CHECK(co_dcf_find(&d, 0x1018, 1) == NULL && co_dcf_find(&d, 0x6060, 0) == NULL);
    for (uint32_t i = 1; i < d.n; i++) /* sorted */
        CHECK(((uint32_t)d.e[i - 1].index << 8 | d.e[i - 1].sub) < ((uint32_t)d.e[i].index << 8 | d.e[i].sub));
    /* errors name the line */
    CHECK(co_dcf_parse(&d, "[1017]\nDataType=0x0006\nAccessType=rw\nDefaultValue=0x1G\n", 1, err, sizeof err) == -1);
    CHECK(strstr(err, "line 1") && strstr(err, "0x1017"));
    CHECK(co_dcf_parse(&d, "[1017]\nDataType=0x0006\nAccessType=rw\nDefaultValue=70000\n", 1, err, sizeof err) == -1);
    CHECK(co_dcf_parse(&d, "\n[1017]\nDataType=0x0009\nAccessType=rw\nDefaultValue=1\n", 1, err, sizeof err) == -1);
    CHECK(strstr(err, "line 2") && strstr(err, "DataType"));
    CHECK(co_dcf_parse(&d,
                       "[1017]\nDataType=6\nAccessType=rw\nDefaultValue=1\n[1017]\nDataType=6\nAccessType=rw\n"
                       "DefaultValue=2\n",
                       1, err, sizeof err) == -1);
    CHECK(strstr(err, "twice") != NULL);
    CHECK(co_dcf_load(&d, "drives/no-such.dcf", 1, err, sizeof err) == -1 && strstr(err, "no-such.dcf"));
}

/* The shipped EDS describes the firmware's PDO layout and heartbeat settings (one fact, checked). */
static void test_shipped_eds(void)
{
    struct fw_config cfg;
    fw_config_defaults(&cfg);
    struct co_dcf d;
    char err[200];
    for (int j = 0; j < FW_NJ; j++) {
        CHECK(co_dcf_load(&d, EDS_PATH, (uint8_t)cfg.joint[j].node_id, err, sizeof err) == 0);
        CHECK(co_boot_check_dcf(&d, &cfg, j, err, sizeof err) == 0);
    }
    cfg.joint[1].tpdo2_cob_id = 0x290;
    CHECK(co_dcf_load(&d, EDS_PATH, 2, err, sizeof err) == 0);
    CHECK(co_boot_check_dcf(&d, &cfg, 1, err, sizeof err) == -1 && strstr(err, "0x1801 sub 1"));
    fw_config_defaults(&cfg);
    cfg.master_node_id = 100; /* 0x1016 still guards node 127 */
    CHECK(co_boot_check_dcf(&d, &cfg, 1, err, sizeof err) == -1 && strstr(err, "0x1016"));
}

static int boot_to(enum fw_state st, int max)
{
    for (int k = 0; k < max && s.core.state == FW_STATE_BOOT; k++)
        sim_step(&s);
    return s.core.state == st;
}

/* Boot-up with the shipped EDS plus commissioned values as DCF: every drive is written by the CiA 301
 * PDO procedure and ends configured; then a flight-ready IDLE. */
static void test_boot_with_dcf(void)
{
    char *eds = read_file(EDS_PATH), err[200];
    CHECK(eds != NULL);
    if (!eds) return;
    char *a = insert_after(eds, "[605A]", "ParameterValue=6");
    char *dcf_text = a ? insert_after(a, "[1017]", "ParameterValue=50") : NULL;
    CHECK(dcf_text != NULL);
    CHECK(sim_init(&s) == 0);
    struct co_dcf d;
    for (int j = 0; j < FW_NJ && dcf_text; j++) {
        CHECK(co_dcf_parse(&d, dcf_text, (uint8_t)s.cfg.joint[j].node_id, err, sizeof err) == 0);
        CHECK(fw_core_set_dcf(&s.core, j, &d, err, sizeof err) == 0);
    }
    /* drive 3 was left with another TPDO2 mapping: the DCF puts the firmware's back */
    CHECK(hilp_drive_configure(&s.bus.drive[2], 0x1A01, 1, 0x2C010010) == 0);
    /* the order of node 2's downloads to TPDO2: invalid, count 0, entry, count, valid */
    int order[5] = {-1, -1, -1, -1, -1}, n = 0, downloads = 0;
    for (int k = 0; k < 400 && s.core.state == FW_STATE_BOOT; k++) {
        sim_step(&s);
        for (uint32_t i = 0; i < s.out.n_frames; i++) {
            const struct fw_can_frame *f = &s.out.frames[i];
            if (f->id != 0x602 || (f->data[0] & 0xE0) != 0x20) continue;
            downloads++;
            uint16_t index = (uint16_t)(f->data[1] | f->data[2] << 8);
            uint32_t v = (uint32_t)f->data[4] | (uint32_t)f->data[5] << 8 | (uint32_t)f->data[6] << 16 |
                         (uint32_t)f->data[7] << 24;
            int step = index == 0x1801 && f->data[3] == 1 && v == 0x80000282u   ? 0
                       : index == 0x1A01 && f->data[3] == 0 && (v & 0xFF) == 0  ? 1
                       : index == 0x1A01 && f->data[3] == 1 && v == 0x606C0020u ? 2
                       : index == 0x1A01 && f->data[3] == 0 && (v & 0xFF) == 1  ? 3
                       : index == 0x1801 && f->data[3] == 1 && v == 0x282u      ? 4
                                                                                : -1;
            if (step >= 0 && n < 5) order[n++] = step;
        }
    }
    CHECK(s.core.state == FW_STATE_IDLE && s.core.faults == 0);
    CHECK(n == 5 && order[0] == 0 && order[1] == 1 && order[2] == 2 && order[3] == 3 && order[4] == 4);
    /* 0x1016, 0x1017, 0x6007, 0x605A; RPDO1 and TPDO1 7 each, TPDO2 6, the 5 unused PDOs 3 each; 0x6060 */
    CHECK(downloads == 4 + 7 + 7 + 6 + 5 * 3 + 1);
    for (int j = 0; j < FW_NJ; j++) {
        CHECK(hilp_od_get(&s.bus, &s.plant, &s.plant_cfg, j, 0x605A, 0) == 6);
        CHECK(hilp_od_get(&s.bus, &s.plant, &s.plant_cfg, j, 0x1017, 0) == 50);
        CHECK(hilp_od_get(&s.bus, &s.plant, &s.plant_cfg, j, 0x6060, 0) == 10);
    }
    CHECK(hilp_od_get(&s.bus, &s.plant, &s.plant_cfg, 2, 0x1A01, 1) == 0x606C0020);
    CHECK(sim_boot_and_run(&s) == 0); /* and it flies */
    for (int k = 0; k < 200; k++)
        sim_step(&s);
    CHECK(s.core.state == FW_STATE_RUNNING && s.core.faults == 0);
    sim_free(&s);
    free(dcf_text);
    free(a);
    free(eds);
}

/* A drive refusing a value of the DCF: the boot-up ends with the object and the abort code. */
static void test_dcf_refused(void)
{
    char err[200];
    CHECK(sim_init(&s) == 0);
    struct co_dcf d;
    const char *text = "[605A]\nDataType=0x0003\nAccessType=rw\nDefaultValue=2\nParameterValue=9\n"
                       "[1400sub1]\nDataType=0x0007\nAccessType=rw\nDefaultValue=$NODEID+0x200\n"
                       "[1600sub0]\nDataType=0x0005\nAccessType=rw\nDefaultValue=2\n"
                       "[1600sub1]\nDataType=0x0007\nAccessType=rw\nDefaultValue=0x60400010\n"
                       "[1600sub2]\nDataType=0x0007\nAccessType=rw\nDefaultValue=0x60710010\n"
                       "[1800sub1]\nDataType=0x0007\nAccessType=rw\nDefaultValue=$NODEID+0x180\n"
                       "[1800sub2]\nDataType=0x0005\nAccessType=rw\nDefaultValue=1\n"
                       "[1A00sub0]\nDataType=0x0005\nAccessType=rw\nDefaultValue=2\n"
                       "[1A00sub1]\nDataType=0x0007\nAccessType=rw\nDefaultValue=0x60410010\n"
                       "[1A00sub2]\nDataType=0x0007\nAccessType=rw\nDefaultValue=0x60640020\n"
                       "[1801sub1]\nDataType=0x0007\nAccessType=rw\nDefaultValue=$NODEID+0x280\n"
                       "[1801sub2]\nDataType=0x0005\nAccessType=rw\nDefaultValue=1\n"
                       "[1A01sub0]\nDataType=0x0005\nAccessType=rw\nDefaultValue=1\n"
                       "[1A01sub1]\nDataType=0x0007\nAccessType=rw\nDefaultValue=0x606C0020\n";
    CHECK(co_dcf_parse(&d, text, 2, err, sizeof err) == 0);
    CHECK(fw_core_set_dcf(&s.core, 1, &d, err, sizeof err) == 0);
    CHECK(boot_to(FW_STATE_FAULT, 400));
    CHECK(s.core.first_fault == FW_FAULT_DRIVE_CONFIG && s.core.fault_node == 2);
    CHECK(s.core.fault_object == 0x605A00 && s.core.fault_abort == 0x06090030 && s.core.fault_expected == 9);
    struct fw_status st;
    fw_core_status(&s.core, NULL, &st);
    CHECK(st.fault_object == 0x605A00 && st.fault_abort == 0x06090030 && st.fault_node == 2);
    /* a DCF that maps what the firmware does not read is refused at start-up */
    const char *bad = "[1A01sub1]\nDataType=0x0007\nAccessType=rw\nDefaultValue=0x2C010010\n";
    char *t2 = malloc(strlen(text) + 1);
    CHECK(t2 != NULL);
    if (t2) {
        strcpy(t2, text);
        char *at = strstr(t2, "[1A01sub1]");
        strcpy(at, bad);
        CHECK(co_dcf_parse(&d, t2, 2, err, sizeof err) == 0);
        CHECK(fw_core_set_dcf(&s.core, 1, &d, err, sizeof err) == -1 && strstr(err, "0x1A01 sub 1"));
    }
    free(t2);
    sim_free(&s);
}

/* Identity (0x1000, 0x1018) against the configuration; 0 = not checked. */
static void test_identity(void)
{
    fw_config_defaults(&s.cfg);
    for (int j = 0; j < FW_NJ; j++) { /* the shipped EDS's identity */
        s.cfg.joint[j].device_type = 0x00020192;
        s.cfg.joint[j].vendor_id = 0x004F5646;
        s.cfg.joint[j].product_code = 0x402;
    }
    CHECK(sim_init_cfg(&s) == 0);
    CHECK(boot_to(FW_STATE_IDLE, 400));
    sim_free(&s);
    fw_config_defaults(&s.cfg);
    s.cfg.joint[0].vendor_id = 0x000000FB; /* another vendor's drive expected at node 1 */
    CHECK(sim_init_cfg(&s) == 0);
    CHECK(boot_to(FW_STATE_FAULT, 400));
    CHECK(s.core.first_fault == FW_FAULT_IDENTITY && s.core.fault_node == 1 && s.core.fault_object == 0x101801);
    CHECK(s.core.fault_expected == 0xFB && s.core.fault_code == 0x004F5646 && s.core.fault_abort == 0);
    /* no NMT Start for that drive: it stays pre-operational (the others are configured and started) */
    for (int k = 0; k < 100; k++)
        sim_step(&s);
    CHECK(!s.d[0].operational && s.d[1].operational && s.d[2].operational);
    sim_command(&s, FW_CMD_START);
    sim_step(&s);
    CHECK(s.core.cmd_result == FW_CMD_E_FAULTS);
    /* reset: the boot-up runs again (and fails again: the drive is still not the expected one) */
    sim_command(&s, FW_CMD_RESET_FAULTS);
    sim_step(&s);
    CHECK(s.core.state == FW_STATE_BOOT);
    CHECK(boot_to(FW_STATE_FAULT, 400) && s.core.first_fault == FW_FAULT_IDENTITY);
    sim_free(&s);
}

/* What the torque and position scaling depend on, read back and compared (the plant is the oracle). */
static void test_scaling_readback(void)
{
    struct {
        double rated, gear, counts;
        uint32_t object, expected, actual;
    } cases[] = {
        {120.0, 100.0, 524288.0, 0x607600, 100, 120},       /* rated torque */
        {100.0, 50.0, 524288.0, 0x609101, 100, 50},         /* gear ratio 50:1, 100:1 configured */
        {100.0, 100.0, 262144.0, 0x608F01, 524288, 262144}, /* encoder increments per 100 motor turns */
    };
    for (unsigned i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        CHECK(sim_init(&s) == 0);
        s.plant_cfg.drive[1].rated_torque_mNm = cases[i].rated;
        s.plant_cfg.drive[1].gear_ratio = cases[i].gear;
        s.plant_cfg.drive[1].counts_per_rev = cases[i].counts;
        CHECK(boot_to(FW_STATE_FAULT, 400));
        CHECK(s.core.first_fault == FW_FAULT_DRIVE_CONFIG && s.core.fault_node == 2);
        CHECK(s.core.fault_object == cases[i].object && s.core.fault_expected == cases[i].expected &&
              s.core.fault_code == cases[i].actual);
        sim_free(&s);
    }
}

/* Without a DCF the firmware's PDOs are read and compared: a drive mapping something else is refused. */
static void test_layout_check(void)
{
    CHECK(sim_init(&s) == 0);
    CHECK(hilp_drive_configure(&s.bus.drive[2], 0x1A01, 1, 0x2C010010) == 0);
    CHECK(boot_to(FW_STATE_FAULT, 400));
    CHECK(s.core.first_fault == FW_FAULT_DRIVE_CONFIG && s.core.fault_node == 3 && s.core.fault_object == 0x1A0101);
    CHECK(s.core.fault_expected == 0x606C0020 && s.core.fault_code == 0x2C010010);
    sim_free(&s);
}

/* No boot-up message after NMT Reset communication: FW_FAULT_HEARTBEAT after boot_timeout_ms; once the
 * drive answers, reset boots it. Without nmt_reset_communication no 0x82 goes out. */
static void test_bootup_wait(void)
{
    CHECK(sim_init(&s) == 0);
    s.d[0].hb_enabled = 0;
    int starts = 0, k = 0;
    for (; k < 2000 && s.core.state == FW_STATE_BOOT; k++) {
        sim_step(&s);
        for (uint32_t i = 0; i < s.out.n_frames; i++)
            starts +=
                s.out.frames[i].id == 0 && s.out.frames[i].data[0] == CO_NMT_START && s.out.frames[i].data[1] == 1;
    }
    CHECK(s.core.state == FW_STATE_FAULT && s.core.first_fault == FW_FAULT_HEARTBEAT && s.core.fault_node == 1);
    CHECK(starts == 0);
    CHECK(k >= (int)(s.cfg.boot_timeout_ms * s.cfg.rate_hz / 1000) &&
          k <= (int)(s.cfg.boot_timeout_ms * s.cfg.rate_hz / 1000) + 3);
    s.d[0].hb_enabled = 1;
    sim_command(&s, FW_CMD_RESET_FAULTS);
    sim_step(&s);
    CHECK(s.core.state == FW_STATE_BOOT);
    CHECK(boot_to(FW_STATE_IDLE, 400) && s.core.faults == 0);
    sim_free(&s);

    fw_config_defaults(&s.cfg);
    s.cfg.nmt_reset_communication = 0;
    CHECK(sim_init_cfg(&s) == 0);
    int resets = 0;
    for (k = 0; k < 400 && s.core.state == FW_STATE_BOOT; k++) {
        sim_step(&s);
        for (uint32_t i = 0; i < s.out.n_frames; i++)
            resets += s.out.frames[i].id == 0 && s.out.frames[i].data[0] == CO_NMT_RESET_COMMUNICATION;
    }
    CHECK(s.core.state == FW_STATE_IDLE && resets == 0);
    sim_free(&s);
}

/* Drop the frames of id `id` the drives sent this tick (before the core sees them); how many. */
static int drop_pending(uint32_t id, int max)
{
    int n = 0;
    uint32_t k = 0;
    for (uint32_t i = 0; i < s.npending; i++)
        if (s.pending[i].id == id && n < max)
            n++;
        else
            s.pending[k++] = s.pending[i];
    s.npending = k;
    return n;
}

/* Lost frames do not fail the boot-up: a lost SDO response is asked again after the timeout, a lost
 * boot-up message is replaced by the drive's pre-operational heartbeat. */
static void test_lost_frames(void)
{
    CHECK(sim_init(&s) == 0);
    int lost_bootup = 0, lost_sdo = 0;
    for (int k = 0; k < 400 && s.core.state == FW_STATE_BOOT; k++) {
        sim_step(&s);
        if (!lost_bootup) lost_bootup = drop_pending(0x701, 1);              /* node 1's boot-up after the reset */
        if (lost_bootup && lost_sdo < 2) lost_sdo += drop_pending(0x582, 1); /* node 2: two responses lost */
    }
    CHECK(lost_bootup == 1 && lost_sdo == 2);
    CHECK(s.core.state == FW_STATE_IDLE && s.core.faults == 0);
    sim_free(&s);
    /* a drive that never answers one object: after CO_BOOT_SDO_TRIES timeouts, FW_FAULT_DRIVE_CONFIG */
    CHECK(sim_init(&s) == 0);
    int lost = 0;
    for (int k = 0; k < 1000 && s.core.state == FW_STATE_BOOT; k++) {
        sim_step(&s);
        for (uint32_t i = 0; i < s.npending; i++) /* every answer about 0x6076 from node 3 */
            if (s.pending[i].id == 0x583 && s.pending[i].data[1] == 0x76 && s.pending[i].data[2] == 0x60) {
                s.pending[i] = s.pending[--s.npending];
                lost++;
                break;
            }
    }
    CHECK(lost == CO_BOOT_SDO_TRIES);
    CHECK(s.core.first_fault == FW_FAULT_DRIVE_CONFIG && s.core.fault_node == 3 && s.core.fault_object == 0x607600 &&
          s.core.fault_abort == 0x05040000);
    sim_free(&s);
}

int main(void)
{
    test_dcf_reader();
    test_shipped_eds();
    test_boot_with_dcf();
    test_dcf_refused();
    test_identity();
    test_scaling_readback();
    test_layout_check();
    test_bootup_wait();
    test_lost_frames();
    return CTEST_END("test_fw_boot");
}
