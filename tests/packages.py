"""Which of the five packages each module of the shared suite tests: what ``colcon test``
runs for a package (each package's ``setup.cfg`` points pytest at this suite with
``--package NAME``; ``tests/conftest.py`` then collects only that package's modules).
``make test`` runs them all. Every test module belongs to exactly one package
(``tests/unit/test_package_deps.py`` checks it); a new test module is added here."""
from __future__ import annotations

OWNERS: dict[str, tuple[str, ...]] = {
    'pmlsm_axis': (
        'unit/test_axis.py', 'unit/test_axis_fused.py', 'unit/test_observer.py', 'unit/test_stability.py',
    ),
    'pmlsm_coordinator': (
        'unit/test_coordinator.py', 'unit/test_fuzzy.py', 'unit/test_metrics.py', 'unit/test_profile.py',
    ),
    'pmlsm_identification': (
        'unit/test_identifier.py', 'unit/test_rls.py', 'unit/test_zoh.py',
    ),
    'pmlsm_msgs_py': (
        # the contract, the node runtime, recording; the house rules over every package
        'unit/test_blas.py', 'unit/test_callback_timing.py', 'unit/test_cdr.py', 'unit/test_contract_lint.py',
        'unit/test_contract_properties.py', 'unit/test_dds_profiles.py', 'unit/test_domains.py',
        'unit/test_errors.py', 'unit/test_intra.py', 'unit/test_layers.py', 'unit/test_outside_sender.py',
        'unit/test_package_deps.py', 'unit/test_protocol.py', 'unit/test_realtime.py', 'unit/test_structure_lint.py',
        'unit/test_tap.py',
        'unit/test_views_in_process.py',
        'integration/test_bag.py', 'integration/test_dds_transport.py', 'integration/test_intra_dds.py',
        'integration/test_lifecycle.py', 'integration/test_process_recorder.py', 'integration/test_realtime_graph.py',
        'integration/test_recorder.py', 'integration/test_writer_services.py', 'integration/test_writers.py',
    ),
    'pmlsm_sim': (
        # the plant, the sim node, the bench (engine, launcher, faults, viewer) and the graph
        'unit/test_accuracy.py', 'unit/test_cabinet.py', 'unit/test_canopen.py', 'unit/test_composed_end.py',
        'unit/test_drive_side.py',
        'unit/test_drive_trips.py',
        'unit/test_encoder_loads.py', 'unit/test_engine_compiled.py', 'unit/test_fault_logic.py',
        'unit/test_launch_file.py', 'unit/test_parameter_reference.py', 'unit/test_plant.py', 'unit/test_plots.py',
        'unit/test_run_status.py', 'unit/test_scenario_engine.py', 'unit/test_sweep.py', 'unit/test_tune.py',
        'unit/test_validation.py', 'unit/test_view_params_wait.py',
        'integration/test_distributed.py', 'integration/test_faults.py', 'integration/test_graph.py',
        'integration/test_node_executables.py', 'integration/test_report.py', 'integration/test_two_hosts.py',
        'integration/test_view.py', 'integration/test_view_params.py',
    ),
}


def owner_of(module: str) -> str | None:
    """The package whose tests ``module`` (a path relative to ``tests/``) are, if any."""
    return next((package for package, modules in OWNERS.items() if module in modules), None)
