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
    CHECK(fw_config_parse(&c, "# comment\n  rate_hz = 250  # two fifty\n\njoint2_gear_ratio=160\r\n"
                              "sync_cob_id = 0x090\ncan_interface = vcan0\nfeedforward = 0\n",
                          err, sizeof err) == 0);
    CHECK(c.rate_hz == 250 && c.joint[1].gear_ratio == 160.0 && c.sync_cob_id == 0x90);
    CHECK(strcmp(c.can_interface, "vcan0") == 0 && c.feedforward == 0);
    /* rejected */
    rejects("rate_hz = 1000\n", "rate_hz");          /* bus load above 50 % */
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
    rejects("joint1_velocity_lsb_rpm = 0.001\n", "too small");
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
    return CTEST_END("test_fw_config");
}
