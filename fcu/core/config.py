"""Parameters converted once to SI for the controllers (cm -> m, cdeg -> rad, deg/s -> rad/s).

`FcuConfig.from_params(store)` is called at start and after every parameter change; the hot
path only reads the resulting plain attributes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fcu.core.control.altitude import AltitudeGains
from fcu.core.control.attitude import AttitudeGains
from fcu.core.control.motor_output import MotorShaping
from fcu.core.control.position import PositionGains
from fcu.core.control.rate import RateGains
from fcu.core.estimator.estimator import EstimatorConfig
from fcu.core.params import ParameterStore

CM = 0.01
CDEG = math.radians(0.01)
DEG = math.radians(1.0)


@dataclass(frozen=True, slots=True)
class FcuConfig:
    """Everything the core needs from the parameter store, in SI."""

    frame: str
    estimator: EstimatorConfig
    rate_roll: RateGains
    rate_pitch: RateGains
    rate_yaw: RateGains
    attitude: AttitudeGains
    altitude: AltitudeGains
    position: PositionGains
    motors: MotorShaping
    throttle_hover: float
    hover_learn: int
    angle_max_rad: float
    pilot_yaw_rate_rad_s: float
    pilot_speed_up_m_s: float
    pilot_speed_dn_m_s: float
    pilot_accel_z_m_s2: float
    throttle_deadzone: float
    wp_speed_m_s: float
    wp_speed_up_m_s: float
    wp_speed_dn_m_s: float
    wp_radius_m: float
    wp_accel_m_s2: float
    wp_accel_z_m_s2: float
    jerk_xy_m_s3: float
    jerk_z_m_s3: float
    loiter_speed_m_s: float
    loiter_accel_m_s2: float
    loiter_brake_accel_m_s2: float
    guided_timeout_s: float
    rtl_alt_m: float
    rtl_alt_final_m: float
    rtl_speed_m_s: float
    rtl_loiter_time_s: float
    rtl_climb_min_m: float
    land_speed_m_s: float
    land_speed_high_m_s: float
    land_alt_low_m: float
    disarm_delay_s: float
    arming_check: int
    sysid_mygcs: int
    fs_gcs_enable: int
    fs_gcs_timeout_s: float
    batt_monitor: int
    batt_capacity_mah: float
    batt_arm_volt_v: float
    batt_low_volt_v: float
    batt_crt_volt_v: float
    batt_low_timer_s: float
    batt_fs_low_act: int
    batt_fs_crt_act: int
    fence_enable: bool
    fence_type: int
    fence_action: int
    fence_alt_max_m: float
    fence_radius_m: float
    fence_margin_m: float
    compass_autodec: bool
    auto_options: int
    wp_yaw_behavior: int
    guid_options: int
    rally_limit_km: float
    rally_incl_home: bool
    rc_override_time_s: float
    fs_thr_enable: int
    mis_restart: bool
    yaw_slew_rad_s: float
    thr_mix_min: float  # ATC_THR_MIX_*: share of hover the mixer may lift the collective towards
    thr_mix_max: float
    thr_mix_man: float

    @classmethod
    def from_params(cls, p: ParameterStore, frame: str | None = None) -> FcuConfig:
        """Convert the store's wire-unit values to SI."""
        g = p.get

        def rate(axis: str) -> RateGains:
            a = f"ATC_RAT_{axis}"
            return RateGains(
                g(f"{a}_P"), g(f"{a}_I"), g(f"{a}_D"), g(f"{a}_FF"), g(f"{a}_IMAX"),
                g(f"{a}_FLTT"), g(f"{a}_FLTE"), g(f"{a}_FLTD"),
            )  # fmt: skip

        angle_max = g("ANGLE_MAX") * CDEG
        speed_up = g("WPNAV_SPEED_UP") * CM
        speed_dn = g("WPNAV_SPEED_DN") * CM
        pilot_up = g("PILOT_SPEED_UP") * CM
        pilot_dn = (g("PILOT_SPEED_DN") or g("PILOT_SPEED_UP")) * CM
        wp_speed = g("WPNAV_SPEED") * CM
        loiter_speed = g("LOIT_SPEED") * CM
        if frame is None:
            frame = "X" if int(g("FRAME_TYPE")) == 1 else "+"
        return cls(
            frame=frame,
            estimator=EstimatorConfig(
                use_truth=int(g("AHRS_EKF_TYPE")) == 10,
                ahrs_rp_p=g("AHRS_RP_P"),
                ahrs_yaw_p=g("AHRS_YAW_P"),
                ahrs_gyro_bias_i=g("AHRS_GYRO_BI"),
                declination_rad=g("COMPASS_DEC"),
                gyro_filter_hz=g("INS_GYRO_FILTER"),
                gps_delay_s=g("GPS_DELAY_MS") * 1e-3,
                accel_noise_m_s2=g("EK3_ACC_P_NSE"),
                accel_bias_noise_m_s3=g("EK3_ABIAS_P_NSE"),
                baro_noise_m=g("EK3_ALT_M_NSE"),
                gps_pos_noise_m=g("EK3_POSNE_M_NSE"),
                gps_vel_noise_m_s=g("EK3_VELNE_M_NSE"),
                gps_veld_noise_m_s=g("EK3_VELD_M_NSE"),
                gps_max_eph_m=g("EK3_GPS_CHECK_H"),
                gps_min_sats=int(g("GPS_MIN_SATS")),
            ),
            rate_roll=rate("RLL"),
            rate_pitch=rate("PIT"),
            rate_yaw=rate("YAW"),
            attitude=AttitudeGains(
                g("ATC_ANG_RLL_P"),
                g("ATC_ANG_PIT_P"),
                g("ATC_ANG_YAW_P"),
                g("ATC_ACCEL_R_MAX") * CDEG,
                g("ATC_ACCEL_P_MAX") * CDEG,
                g("ATC_ACCEL_Y_MAX") * CDEG,
                g("ATC_RATE_R_MAX") * DEG,
                g("ATC_RATE_P_MAX") * DEG,
                g("ATC_RATE_Y_MAX") * DEG,
            ),
            altitude=AltitudeGains(
                pos_p=g("PSC_POSZ_P"),
                vel_p=g("PSC_VELZ_P"),
                vel_i=g("PSC_VELZ_I"),
                vel_imax_m_s2=g("PSC_VELZ_IMAX") * CM,
                acc_p=g("PSC_ACCZ_P") * 0.1,
                acc_i=g("PSC_ACCZ_I") * 0.1,
                acc_d=g("PSC_ACCZ_D") * 0.1,
                acc_imax=g("PSC_ACCZ_IMAX") * 0.001,
                acc_filt_e_hz=g("PSC_ACCZ_FLTE"),
                speed_up_m_s=max(speed_up, pilot_up),
                speed_dn_m_s=max(speed_dn, pilot_dn),
                accel_max_m_s2=max(g("WPNAV_ACCEL_Z"), g("PILOT_ACCEL_Z")) * CM,
                angle_boost=bool(g("ATC_ANGLE_BOOST")),
                hover_learn=int(g("MOT_HOVER_LEARN")) > 0,
            ),
            position=PositionGains(
                pos_p=g("PSC_POSXY_P"),
                vel_p=g("PSC_VELXY_P"),
                vel_i=g("PSC_VELXY_I"),
                vel_d=g("PSC_VELXY_D"),
                vel_imax_m_s2=g("PSC_VELXY_IMAX") * CM,
                vel_filt_d_hz=g("PSC_VELXY_FLTD"),
                speed_max_m_s=max(wp_speed, loiter_speed),
                accel_max_m_s2=max(g("LOIT_ACC_MAX"), g("WPNAV_ACCEL")) * CM * 2.0,
                angle_max_rad=angle_max,
            ),
            motors=MotorShaping(
                spin_arm=g("MOT_SPIN_ARM"),
                spin_min=g("MOT_SPIN_MIN"),
                spin_max=g("MOT_SPIN_MAX"),
                thrust_expo=g("MOT_THST_EXPO"),
                bat_volt_max_v=g("MOT_BAT_VOLT_MAX"),
                bat_volt_min_v=g("MOT_BAT_VOLT_MIN"),
                spool_time_s=g("MOT_SPOOL_TIME"),
            ),
            throttle_hover=g("MOT_THST_HOVER"),
            hover_learn=int(g("MOT_HOVER_LEARN")),
            angle_max_rad=angle_max,
            pilot_yaw_rate_rad_s=g("PILOT_Y_RATE") * DEG,
            pilot_speed_up_m_s=pilot_up,
            pilot_speed_dn_m_s=pilot_dn,
            pilot_accel_z_m_s2=g("PILOT_ACCEL_Z") * CM,
            throttle_deadzone=g("THR_DZ") / 1000.0,
            wp_speed_m_s=wp_speed,
            wp_speed_up_m_s=speed_up,
            wp_speed_dn_m_s=speed_dn,
            wp_radius_m=g("WPNAV_RADIUS") * CM,
            wp_accel_m_s2=g("WPNAV_ACCEL") * CM,
            wp_accel_z_m_s2=g("WPNAV_ACCEL_Z") * CM,
            jerk_xy_m_s3=g("PSC_JERK_XY"),
            jerk_z_m_s3=g("PSC_JERK_Z"),
            loiter_speed_m_s=loiter_speed,
            loiter_accel_m_s2=g("LOIT_ACC_MAX") * CM,
            loiter_brake_accel_m_s2=g("LOIT_BRK_ACCEL") * CM,
            guided_timeout_s=g("GUID_TIMEOUT"),
            rtl_alt_m=g("RTL_ALT") * CM,
            rtl_alt_final_m=g("RTL_ALT_FINAL") * CM,
            rtl_speed_m_s=(g("RTL_SPEED") or g("WPNAV_SPEED")) * CM,
            rtl_loiter_time_s=g("RTL_LOIT_TIME") * 1e-3,
            rtl_climb_min_m=g("RTL_CLIMB_MIN") * CM,
            land_speed_m_s=g("LAND_SPEED") * CM,
            land_speed_high_m_s=(g("LAND_SPEED_HIGH") or g("WPNAV_SPEED_DN")) * CM,
            land_alt_low_m=g("LAND_ALT_LOW") * CM,
            disarm_delay_s=g("DISARM_DELAY"),
            arming_check=int(g("ARMING_CHECK")),
            sysid_mygcs=int(g("SYSID_MYGCS")),
            fs_gcs_enable=int(g("FS_GCS_ENABLE")),
            fs_gcs_timeout_s=g("FS_GCS_TIMEOUT"),
            batt_monitor=int(g("BATT_MONITOR")),
            batt_capacity_mah=g("BATT_CAPACITY"),
            batt_arm_volt_v=g("BATT_ARM_VOLT"),
            batt_low_volt_v=g("BATT_LOW_VOLT"),
            batt_crt_volt_v=g("BATT_CRT_VOLT"),
            batt_low_timer_s=g("BATT_LOW_TIMER"),
            batt_fs_low_act=int(g("BATT_FS_LOW_ACT")),
            batt_fs_crt_act=int(g("BATT_FS_CRT_ACT")),
            fence_enable=bool(g("FENCE_ENABLE")),
            fence_type=int(g("FENCE_TYPE")),
            fence_action=int(g("FENCE_ACTION")),
            fence_alt_max_m=g("FENCE_ALT_MAX"),
            fence_radius_m=g("FENCE_RADIUS"),
            fence_margin_m=g("FENCE_MARGIN"),
            compass_autodec=bool(g("COMPASS_AUTODEC")),
            auto_options=int(g("AUTO_OPTIONS")),
            wp_yaw_behavior=int(g("WP_YAW_BEHAVIOR")),
            guid_options=int(g("GUID_OPTIONS")),
            rally_limit_km=g("RALLY_LIMIT_KM"),
            rally_incl_home=bool(g("RALLY_INCL_HOME")),
            rc_override_time_s=g("RC_OVERRIDE_TIME"),
            fs_thr_enable=int(g("FS_THR_ENABLE")),
            mis_restart=bool(g("MIS_RESTART")),
            yaw_slew_rad_s=g("ATC_SLEW_YAW") * CDEG,
            thr_mix_min=g("ATC_THR_MIX_MIN"),
            thr_mix_max=g("ATC_THR_MIX_MAX"),
            thr_mix_man=g("ATC_THR_MIX_MAN"),
        )
