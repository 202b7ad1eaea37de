/* test_fw_pdo.c - PDO/NMT/SYNC/heartbeat byte layouts and the joint unit scaling of docs/can.md. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "canopen.h"
#include "config.h"
#include "ctest.h"

CTEST_STATE;

int main(void)
{
    struct fw_can_frame f;
    /* RPDO1: controlword 0x000F, target torque -500 per mille, little-endian, DLC 4 (0x6060 goes by SDO) */
    struct co_rpdo r = {0x000F, -500, 10}, r2 = {0, 0, 0};
    co_pack_rpdo(0x202, &r, &f);
    const uint8_t rb[4] = {0x0F, 0x00, 0x0C, 0xFE};
    CHECK(f.id == 0x202 && f.len == 4 && memcmp(f.data, rb, 4) == 0);
    CHECK(f.data[4] == 0 && f.data[5] == 0 && f.data[6] == 0 && f.data[7] == 0);
    CHECK(co_unpack_rpdo(&f, &r2) == 0 && r2.controlword == 0x000F && r2.target_torque_pm == -500 && r2.mode == 0);
    f.len = 5;
    CHECK(co_unpack_rpdo(&f, &r2) == -1);
    /* TPDO1: statusword 0x0627, position -123456 (0xFFFE1DC0), DLC 6; TPDO2: velocity -2 (32 bit), DLC 4 */
    struct co_tpdo t = {0x0627, -123456, -2}, t2 = {0, 0, 77};
    co_pack_tpdo(0, 0x181, &t, &f);
    const uint8_t tb[6] = {0x27, 0x06, 0xC0, 0x1D, 0xFE, 0xFF};
    CHECK(f.id == 0x181 && f.len == 6 && memcmp(f.data, tb, 6) == 0);
    CHECK(co_unpack_tpdo(0, &f, &t2) == 0 && t2.statusword == 0x0627 && t2.position == -123456 && t2.velocity == 77);
    co_pack_tpdo(1, 0x281, &t, &f);
    const uint8_t tv[4] = {0xFE, 0xFF, 0xFF, 0xFF};
    CHECK(f.id == 0x281 && f.len == 4 && memcmp(f.data, tv, 4) == 0);
    CHECK(co_unpack_tpdo(1, &f, &t2) == 0 && t2.velocity == -2 && t2.position == -123456);
    const uint8_t tb2[6] = {0x40, 0x00, 0x00, 0x00, 0x04, 0x00};
    f.len = 6;
    memcpy(f.data, tb2, 6);
    CHECK(co_unpack_tpdo(0, &f, &t2) == 0 && t2.statusword == 0x0040 && t2.position == 262144);
    CHECK(co_unpack_tpdo(1, &f, &t2) == -1); /* TPDO2 is 4 bytes */
    f.len = 8;
    CHECK(co_unpack_tpdo(0, &f, &t2) == -1);
    CHECK(co_unpack_tpdo(2, &f, &t2) == -1); /* no TPDO3 in the layout */
    /* the layout: every mapping is whole bytes and fits a classic frame */
    for (int tx = 0; tx < 2; tx++)
        for (int n = 0; n < 4; n++) {
            const uint32_t *m;
            uint32_t k = co_pdo_layout(tx, n, &m), bits = 0;
            for (uint32_t i = 0; i < k; i++) {
                CHECK((m[i] & 0xFF) % 8 == 0);
                bits += m[i] & 0xFF;
            }
            CHECK(bits <= 64 && co_pdo_len(tx, n) == bits / 8);
            CHECK((k > 0) == (n < (tx ? CO_N_TPDO : CO_N_RPDO)));
        }
    /* NMT, SYNC, heartbeat */
    co_nmt(0x01, 3, &f);
    CHECK(f.id == 0 && f.len == 2 && f.data[0] == 1 && f.data[1] == 3);
    co_sync(0x080, 0, &f);
    CHECK(f.id == 0x080 && f.len == 0);
    co_sync(0x080, 240, &f);
    CHECK(f.id == 0x080 && f.len == 1 && f.data[0] == 240);
    /* SYNC counter (CiA 301): 1 first, 1..overflow, wraps to 1; skipped periods are counted */
    CHECK(co_sync_counter_next(0, 1, 0) == 0 && co_sync_counter_next(7, 1, 0) == 0);
    CHECK(co_sync_counter_next(0, 3, 5) == 1);
    CHECK(co_sync_counter_next(1, 1, 5) == 2 && co_sync_counter_next(4, 1, 5) == 5);
    CHECK(co_sync_counter_next(5, 1, 5) == 1 && co_sync_counter_next(4, 3, 5) == 2);
    CHECK(co_sync_counter_next(240, 1, 240) == 1 && co_sync_counter_next(2, 1, 2) == 1);
    CHECK(co_sync_counter_next(3, 1001, 240) == (3 - 1 + 1001) % 240 + 1);
    {
        struct fw_config cc;
        fw_config_defaults(&cc);
        CHECK(cc.sync_counter_overflow == 0 && fw_config_check(&cc, NULL, 0) == 0);
        cc.sync_counter_overflow = 1;
        CHECK(fw_config_check(&cc, NULL, 0) != 0);
        cc.sync_counter_overflow = 241;
        CHECK(fw_config_check(&cc, NULL, 0) != 0);
        cc.sync_counter_overflow = 2;
        CHECK(fw_config_check(&cc, NULL, 0) == 0);
        cc.sync_counter_overflow = 240;
        CHECK(fw_config_check(&cc, NULL, 0) == 0);
    }
    co_heartbeat(127, 5, &f);
    CHECK(f.id == 0x77F && f.len == 1 && f.data[0] == 5);

    /* scaling with the defaults: 524288 counts/rev, gear 100, 100 mN m rated, 1 rpm/LSB */
    struct fw_config c;
    fw_config_defaults(&c);
    struct fw_joint_config *j = &c.joint[0];
    const double pi = 3.14159265358979323846;
    CHECK_NEAR(co_joint_angle_rad(j, 131072), pi / 2, 1e-12);
    CHECK_NEAR(co_joint_angle_rad(j, -262144), -pi, 1e-12);
    CHECK_NEAR(co_joint_rate_rad_s(j, 1000), 1000 * 2 * pi / 60 / 100, 1e-12);
    CHECK(co_torque_to_pm(j, 5.0) == 500);    /* 5 N m / (100 * 0.1 N m) = 0.5 = 500 per mille */
    CHECK(co_torque_to_pm(j, -0.0104) == -1); /* rounding */
    CHECK(co_torque_to_pm(j, 1e9) == 32767);  /* saturation */
    CHECK(co_torque_to_pm(j, -1e9) == -32767);
    CHECK(co_torque_to_pm(j, NAN) == 0);
    CHECK_NEAR(co_pm_to_torque_Nm(j, 500), 5.0, 1e-12);
    CHECK(co_joint_rate_to_velocity(j, 40.0) == 38197); /* 32 bits: 40 rad/s x 100 x 60 / 2 pi rpm */
    CHECK(co_joint_rate_to_velocity(j, 1e12) == 2147483647);
    /* direction and offset */
    j->direction = -1;
    j->encoder_offset_counts = 1000;
    CHECK_NEAR(co_joint_angle_rad(j, 1000 + 131072), -pi / 2, 1e-12);
    CHECK(co_joint_angle_to_position(j, -pi / 2) == 1000 + 131072);
    CHECK_NEAR(co_joint_rate_rad_s(j, 100), -100 * 2 * pi / 60 / 100, 1e-12);
    CHECK(co_torque_to_pm(j, 1.0) == -100);
    /* round trips over the joint range: quantisation only */
    for (double th = -2.9; th <= 2.9; th += 0.37) {
        CHECK_NEAR(co_joint_angle_rad(j, co_joint_angle_to_position(j, th)), th, 2 * pi / 524288);
        CHECK_NEAR(co_joint_rate_rad_s(j, co_joint_rate_to_velocity(j, th / 3)), th / 3, 2 * pi / 60 / 100);
    }
    return CTEST_END("test_fw_pdo");
}
