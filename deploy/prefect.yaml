# Scheduled dataset builds on a work pool.
#
#   prefect work-pool create imengine --type process
#   prefect deploy --prefect-file deploy/prefect.yaml --all     (from the repository root)
#   prefect worker start --pool imengine                        (on every host that builds)
#
# `imengine serve --cron ... --manifest ... --out ...` serves the same deployment
# from one process instead, without a work pool.
name: imengine
prefect-version: 3.9.4

pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $IMENGINE_REPO }}"

deployments:
  - name: nightly-build
    description: Rebuild the benchmark dataset every night; cached stages are not recomputed.
    entrypoint: flows/build.py:build_dataset
    parameters:
      manifest: assets/manifests/goal_benchmark.yaml
      out: "{{ $IMENGINE_OUT }}"
      editor: simulated
    schedules:
      - cron: "0 2 * * *"
        timezone: UTC
        active: true
    work_pool:
      name: imengine
      work_queue_name: default
      job_variables:
        env:
          PREFECT_SERVER_ANALYTICS_ENABLED: "false"

  - name: rerun-failed
    description: Rerun the failed scenes of the nightly build (on demand).
    entrypoint: flows/rerun.py:rerun_failed
    parameters:
      out: "{{ $IMENGINE_OUT }}"
    work_pool:
      name: imengine
      work_queue_name: default
