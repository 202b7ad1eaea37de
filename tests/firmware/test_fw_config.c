/* test_fw_config.c - configuration parser and value checks: defaults, the example file, and rejected inputs. */
#include <stdio.h>
#include <string.h>

#include "config.h"
#include "ctest.h"

CTEST_STATE;

static int parse(const char *text, char *err)
{
    struct fw_config c;
    fw_config_defaults(&c);
    return fw_config_parse(&c, text, err, 256);
}

static void rejects(const char *text, const char *needle)
{
    char err[256] = "";
    int r = parse(text, err);
    CHECK(r == -1);
    if (r != -1 || !strstr(err, needle)) fprintf(stderr, "input '%s': error '%s' lacks '%s'\n", text, err, needle);
    CHECK(strstr(err, needle) != NULL);
}

int main(void)
{
    struct fw_config c;
    char err[256];
    fw_config_defaults(&c);
    CHECK(fw_config_check(&c, err, sizeof err) == 0);
    CHECK(c.rate_hz == 500 && c.joint[2].node_id == 3 && c.joint[2].tpdo_cob_id == 0x183);
    /* the example file shipped with the firmware equals the defaults where it sets them */
    struct fw_config e;
    fw_config_defaults(&e);
    CHECK(fw_config_load(&e, "firmware/ovf-fw.conf", err, sizeof err) == 0);
    CHECK(memcmp(&e, &c, sizeof c) == 0);
    /* values, hex, comments, spaces, joint keys */
    fw_config_defaults(&c);
    CHECK(fw_config_parse(&c,
                          "# comment\n  rate_hz = 250  # two fifty\n\njoint2_gear_ratio=160\r\n"
                          "sync_cob_id = 0x090\ncan_interface = vcan0\nfeedforward = 0\n",
                          err, sizeof err) == 0);
    CHECK(c.rate_hz == 250 && c.joint[1].gear_ratio == 160.0 && c.sync_cob_id == 0x90);
    CHECK(strcmp(c.can_interface, "vcan0") == 0 && c.feedforward == 0);
    /* rejected */
    rejects("rate_hz = 1000\n", "rate_hz"); /* bus load above 50 % */
    rejects("rate_hz = 500x\n", "line 1");
    rejects("\nrate_hz = -5\n", "line 2");
    rejects("nonsense = 1\n", "unknown key");
    rejects("joint4_node_id = 4\n", "unknown key");
    rejects("rate_hz\n", "expected 'key = value'");
    rejects("gc_per_s = nan\n", "finite");
    rejects("time_dilation = 0.5\n", "time_dilation");
    rejects("joint2_node_id = 1\n", "not unique");
    rejects("joint1_node_id = 127\n", "master_node_id");
    rejects("joint1_node_id = 0\n", "joint1_node_id");
    rejects("joint3_tpdo_cob_id = 0x182\n", "used twice");
    rejects("joint1_rpdo_cob_id = 0x600\n", "joint1_rpdo_cob_id");
    rejects("joint1_direction = 0\n", "direction");
    rejects("joint1_min_rad = 1\njoint1_max_rad = 0.5\n", "min_rad");
    rejects("joint2_max_rad = 4\n", "max_rad");
    rejects("joint1_encoder_counts_per_rev = 1000.5\n", "encoder_counts_per_rev");
    rejects("joint1_velocity_lsb_rpm = 0.0000001\n", "too small"); /* 2 x rate_max beyond the 32-bit 0x606C */
    rejects("joint1_velocity_lsb_rpm = 50\n", "too coarse");
    rejects("joint1_torque_max_Nm = 400\n", "INTEGER16");
    rejects("joint1_rate_cmd_max_rad_s = 2\n", "rate_cmd_max_rad_s");
    rejects("joint1_integral_max_Nm = 6\n", "integral_max_Nm");
    rejects("joint1_kp_Nm_per_rad = 0\n", "kp");
    rejects("vision_stale_ms = 300\n", "vision_stale_ms");
    rejects("start_pos_max_m = 0.2\n", "start_pos_max_m");
    rejects("traj_path =\n", "traj_path");
    rejects("feedforward = 2\n", "feedforward");
    rejects("sched_fifo_priority = 100\n", "sched_fifo_priority");
    rejects("sync_cob_id = 0x081\n", "used twice"); /* EMCY of node 1 */
    rejects("robot_link2_mass_kg = 0\n", "robot_");
    rejects("robot_chaser_mass_kg = 5000\n", "implausible");
    rejects("robot_link3_com_x_m = 0.5\n", "robot_link3_com");
    fw_config_defaults(&c);
    CHECK(fw_config_parse(&c, "robot_link1_mass_kg = 3.1\nrobot_mount_y_m = 0.002\n", err, sizeof err) == 0);
    CHECK(c.robot.link[0].mass == 3.1 && c.robot.mount[1] == 0.002 && c.robot.link[1].mass == 2.82);
    char longline[700];
    memset(longline, 'a', sizeof longline - 1);
    longline[sizeof longline - 1] = '\0';
    rejects(longline, "longer than");
    char longval[400];
    snprintf(longval, sizeof longval, "can_interface = %0300d\n", 1);
    rejects(longval, "longer than");
    CHECK(fw_config_load(&e, "/nonexistent/ovf-fw.conf", err, sizeof err) == -1 && strstr(err, "No such file"));

    /* leading zeros are decimal, never octal */
    fw_config_defaults(&c);
    CHECK(fw_config_parse(&c, "rate_hz = 0500\njoint1_node_id = 010\nsync_cob_id = 0x0080\n", err, sizeof err) == 0);
    CHECK(c.rate_hz == 500 && c.joint[0].node_id == 10 && c.sync_cob_id == 0x80);
    /* the PDO COB-ids follow a given node id (CiA 301 predefined connection set) unless set */
    CHECK(c.joint[0].rpdo_cob_id == 0x20A && c.joint[0].tpdo_cob_id == 0x18A && c.joint[1].rpdo_cob_id == 0x202);
    fw_config_defaults(&c);
    CHECK(fw_config_parse(&c, "joint1_tpdo_cob_id = 0x1A0\njoint1_node_id = 9\n", err, sizeof err) == 0);
    CHECK(c.joint[0].rpdo_cob_id == 0x209 && c.joint[0].tpdo_cob_id == 0x1A0);
    CHECK(c.joint[0].tpdo2_cob_id == 0x289); /* TPDO2 follows the node id too */
    /* boot-up keys: the DCF path, the identity (0 = not checked), NMT Reset communication 0/1 */
    fw_config_defaults(&c);
    CHECK(c.nmt_reset_communication == 1 && c.joint[1].dcf[0] == 0 && c.joint[1].vendor_id == 0);
    CHECK(fw_config_parse(&c, "joint2_dcf = /etc/ovf-fw/drive2.dcf\njoint2_vendor_id = 0x4F5646\n", err, sizeof err) ==
          0);
    CHECK(strcmp(c.joint[1].dcf, "/etc/ovf-fw/drive2.dcf") == 0 && c.joint[1].vendor_id == 0x4F5646);
    rejects("nmt_reset_communication = 2\n", "nmt_reset_communication");
    rejects("joint3_tpdo2_cob_id = 0x183\n", "used twice");
    rejects("rate_hz = 513\n", "rate_hz"); /* 50 % bus load with TPDO1 + TPDO2 (docs/can.md section 8) */
    rejects("rate_hz = 08\n", "line 1");   /* in range as decimal? 8 < 50: a range error, with its line */
    rejects("rate_hz = 5e2\n", "decimal or 0x-hex");
    rejects("rate_hz = +500\n", "decimal or 0x-hex");
    rejects("sync_cob_id = 0x\n", "line 1");
    /* range and consistency errors name the line that set the key */
    rejects("\n\nrate_hz = 1000\n", "line 3: rate_hz");
    rejects("# x\njoint2_max_rad = 4\n", "line 2: joint2");
    rejects("joint1_min_rad = 1\njoint1_max_rad = 0.5\n", "line 2: joint1");
    rejects("vision_timeout_ms = 40\n", "line 1: vision_stale_ms");
    rejects("\njoint3_tpdo_cob_id = 0x182\n", "line 2: COB-id");
    for (size_t i = 0;; i++) {
        char key[64], text[128], e2[256] = "";
        if (fw_config_key(i, key, sizeof key) != 0) break;
        CHECK(fw_config_value(&c, key, text, sizeof text) == 0);
        /* every key's out-of-range value is reported on its own line */
        snprintf(text, sizeof text, "\n\n%s = %s\n", key, strstr(key, "_id") ? "4000" : "1e30");
        if (strstr(key, "interface") || strstr(key, "address") || strstr(key, "path") || strstr(key, "dir") ||
            strstr(key, "device"))
            continue;
        if (parse(text, e2) != 0 && strncmp(e2, "line 3: ", 8) != 0) {
            fprintf(stderr, "%s: '%s' lacks its line\n", key, e2);
            CHECK(0);
        }
    }
    /* every value prints as text that parses back to the same value */
    fw_config_defaults(&e);
    CHECK(fw_config_parse(&e,
                          "joint2_gear_ratio = 0.1e3\nrobot_link1_mass_kg = 2.8100000000000001\n"
                          "log_dir = /tmp/runs#1\n",
                          err, sizeof err) == 0);
    static char all[16384];
    size_t used = 0;
    for (size_t i = 0;; i++) {
        char key[64], val[300];
        if (fw_config_key(i, key, sizeof key) != 0) break;
        CHECK(fw_config_value(&e, key, val, sizeof val) == 0);
        used += (size_t)snprintf(all + used, sizeof all - used, "%s = %s\n", key, val);
        CHECK(used < sizeof all);
    }
    fw_config_defaults(&c);
    CHECK(fw_config_parse(&c, all, err, sizeof err) == 0);
    CHECK(memcmp(&c, &e, sizeof c) == 0);
    CHECK(fw_config_value(&e, "no_such_key", err, sizeof err) == -1);
    /* '#' starts a comment only at the start of the line or after a blank */
    fw_config_defaults(&c);
    CHECK(fw_config_parse(&c, "log_dir = runs#1/traj.bin   # the run\n#traj_path = x\n", err, sizeof err) == 0);
    CHECK(fw_config_parse(&c, "serial_device =#none\n", err, sizeof err) == 0 && c.serial_device[0] == '\0');
    CHECK(strcmp(c.log_dir, "runs#1/traj.bin") == 0 && strcmp(c.traj_path, "/var/lib/ovf-fw/trajectory.bin") == 0);
    /* a key given twice is an error, not "the last one wins" */
    rejects("rate_hz = 250\n\nrate_hz = 300\n", "line 3: rate_hz is already set on line 1");
    rejects("joint1_gear_ratio = 50\njoint1_gear_ratio = 50\n", "already set");
    /* interface names the kernel accepts (IFNAMSIZ - 1 characters) and an IPv4 bind address */
    fw_config_defaults(&c);
    CHECK(fw_config_parse(&c, "can_interface = abcdefghijklmno\n", err, sizeof err) == 0);
    rejects("can_interface = abcdefghijklmnop\n", "line 1: can_interface");
    rejects("can_interface = 0123456789012345678901234567890\n", "can_interface");
    rejects("can_interface = a/b\n", "can_interface");
    rejects("vision_bind_address = banana\n", "line 1: vision_bind_address 'banana' is not an IPv4 address");
    rejects("vision_bind_address = 10.0.0.256\n", "vision_bind_address");
    rejects("# \xff\xfe\n", "line 1: not UTF-8");
    rejects("rate_hz = 500\nlog_dir = /tmp/\xc3\n", "line 2: not UTF-8");
    rejects("log_dir = /tmp/\xed\xa0\x80\n", "not UTF-8"); /* a surrogate */
    fw_config_defaults(&c);
    CHECK(fw_config_parse(&c, "log_dir = /tmp/\xc3\xa9t\xc3\xa9 # caf\xc3\xa9\n", err, sizeof err) == 0);
    rejects("vision_sender_address = camera\n", "line 1: vision_sender_address");
    rejects("vision_sender_port = 65536\n", "line 1: vision_sender_port");
    return CTEST_END("test_fw_config");
}
