"""Test tiers: which tests carry the ``system`` and ``slow`` markers (pytest.ini).

``system``: starts processes (the CLI, node processes, a subprocess bench), builds or
installs (colcon, pip), or runs the demo. ``slow``: in-process, but over about a second
each here (many frames through the detector core, seconds of DDS traffic, rendering).
``./dev test -m "not slow and not system"`` is the fast tier; ``./dev test`` (CI) runs all.

Tests in the files below get their marker here (one list, not a decorator in every file);
a test may also carry the marker itself (``@pytest.mark.system``). Keys are
``file::function`` (every parametrisation of the function) or ``file`` (every test in it).
"""

SYSTEM = {
    "test_bad_bags.py",
    "test_bench.py",
    "test_cli.py",
    "test_demo.py",
    "test_dev.py",
    "test_install.py",
    "test_faults.py::test_kill_and_restart_tracker_then_detector",
    "test_follower.py",
    "test_faults.py::test_bad_yaml_at_start_up_is_a_clear_error_naming_the_key",
    "test_node_executor.py::test_node_processes_exit_cleanly_on_sigint_and_sigterm",
    "test_node_executor.py::test_unknown_executor_kind_is_a_clear_error",
    "test_node_signals.py",
    "test_replay.py::test_ctrl_c_on_replay_exits_0_with_its_summary",
    "test_tracking.py::test_module_does_not_import_rclpy",
}

SLOW = {
    "test_detector_bags.py",
    "test_tracker_bags.py",
    "test_detector_paper.py",
    "test_bags.py::test_round_trip_with_rosbags",
    "test_control.py::test_fuzz_never_nan_always_in_range",
    "test_detector_input.py::test_a_result_with_a_non_finite_number_is_dropped_and_counted",
    "test_detector_input.py::test_fuzz_float_and_16bit_frames_publish_only_finite_numbers",
    "test_detector_input.py::test_many_sizes_keep_the_candidates_and_memory_bounded",
    "test_detector_input.py::test_no_publisher_on_the_camera_topic_is_warned_with_the_other_topic",
    "test_detector_input.py::test_no_warning_while_frames_come",
    "test_detector_input.py::test_one_odd_frame_per_good_frame_never_blinds_the_detector",
    "test_egomotion.py::test_detector_ego_does_not_follow_the_kicking_patch",
    "test_faults.py::test_bag_loop_stamps_jump_back_reset_cleanly",
    "test_faults.py::test_flood_keeps_latency_bounded_and_counts_drops",
    "test_faults.py::test_idle_frames_run_in_the_callback_and_a_slow_one_leaves_no_backlog",
    "test_faults.py::test_soak_counts_a_real_loss_and_keeps_its_pace",
    "test_faults.py::test_soak_short_run_reports_and_loses_nothing",
    "test_footage.py::test_contact_sheet_is_small",
    "test_kickrate.py::test_kick_rate_of_a_boxed_diver_matches_the_truth",
    "test_kickrate.py::test_antiphase_bifins_show_at_twice_the_kick",
    "test_footage.py::test_directions_and_apparent_size_follow_the_motion",
    "test_footage.py::test_fins_flicker_at_the_kick_frequency",
    "test_footage.py::test_frames_have_the_documented_format",
    "test_footage.py::test_legs_kick_in_antiphase",
    "test_footage.py::test_negatives_have_no_diver_in_the_truth",
    "test_footage.py::test_ocean_haze_takes_the_contrast_of_distant_divers",
    "test_footage.py::test_pixels_that_change_with_the_diver_lie_in_its_box",
    "test_footage.py::test_rendering_is_deterministic_from_the_seed",
    "test_footage.py::test_truth_csv_round_trip",
    "test_footage.py::test_truth_velocity_matches_the_box_motion",
    "test_fuzz.py::test_detector_fuzz_10000_bad_frames",
    "test_fuzz.py::test_detector_fuzz_over_dds",
    "test_fuzz.py::test_servo_fuzz_never_commands_nan_or_out_of_range",
    "test_node_pipeline.py::test_frames_in_spectra_and_track_out_with_stamps",
    "test_node_pipeline.py::test_malformed_image_is_skipped_and_node_keeps_going",
    "test_node_pipeline.py::test_silence_turns_the_track_lost_then_searching",
    "test_node_servo.py::test_disabled_publishes_zeros_and_service_enables",
    "test_node_servo.py::test_lost_state_means_zero",
    "test_node_servo.py::test_silence_ramps_to_zero_within_stale_timeout",
    "test_replay.py::test_replay_preserves_order_stamps_rate_and_qos",
    "test_sim.py::test_following_turn_keeps_a_crossing_diver_nearer_the_centre",
    "test_sim.py::test_sim_node_publishes_and_obeys",
    "test_spectra.py::test_build_reference_peaks_in_band",
    "test_spectra.py::test_ego_motion_follows_a_camera_pan",
    "test_spectra.py::test_ego_motion_ignores_a_bright_bubble_sweeping_across_open_water",
    "test_spectra.py::test_kick_frequency_within_one_bin",
    "test_spectra.py::test_kicking_patch_found_along_each_direction_by_the_map",
    "test_spectra.py::test_negatives_give_no_candidates",
    "test_spectra.py::test_paper_layout_modes",
    "test_spectra.py::test_reset_on_resolution_change_and_time_going_back",
    "test_spectra.py::test_set_config_thresholds_keep_window_geometry_resets",
    "test_spectra.py::test_shipped_reference_is_the_synthetic_one",
    "test_spectra.py::test_stationary_map_alone_misses_a_moving_patch",
    "test_spectra_cache.py::test_cached_tables_give_the_recomputed_result",
    "test_tools.py::test_track_and_evaluate_agree_on_the_time_to_acquire",
    "test_tools.py::test_evaluate_an_image_folder_finds_its_ground_truth",
    "test_tools.py::test_evaluate_a_video_finds_the_truth_beside_it",
    "test_tools.py::test_evaluate_says_where_it_looked_for_missing_truth",
    "test_tools.py::test_truth_boxes_of_every_source_kind",
    "test_tracking.py::test_average_nis_is_inside_the_chi_square_band",
    "test_tracking.py::test_constant_velocity",
    "test_tracking.py::test_crossing_diver_does_not_steal_the_track",
    "test_tracking.py::test_manoeuvres_are_followed",
    "test_tracking.py::test_position_state_is_not_worse_than_velocity_state",
    "test_tracking.py::test_tracker_replaces_a_far_start_instead_of_pulling_it_in",
    "test_tracking.py::test_ukf_converges_within_the_papers_5_to_7_iterations",
}


def marker_for(path_name: str, function: str) -> list[str]:
    """The tier markers of test ``function`` in test file ``path_name``."""
    out = []
    for name, table in (("system", SYSTEM), ("slow", SLOW)):
        if path_name in table or f"{path_name}::{function}" in table:
            out.append(name)
    return out
