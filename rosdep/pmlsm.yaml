# rosdep keys for this project's PyPI-only dependencies. rosdistro has no key for them
# (checked against ros/rosdistro 8468e88ccd of 2026-08-22, rosdep/python.yaml); the keys
# follow its naming for pip rules (python3-<name>-pip). The versions are those of
# requirements.txt; rosdep's pip rules cannot pin them. To let `rosdep install --from-paths
# src` resolve them:
#   echo "yaml file://$PWD/rosdep/pmlsm.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-pmlsm.list
#   rosdep update
python3-dask-pip:
  '*':
    pip:
      packages: [dask]
python3-distributed-pip:
  '*':
    pip:
      packages: [distributed]
python3-optuna-pip:
  '*':
    pip:
      packages: [optuna]
python3-mcap-pip:
  '*':
    pip:
      packages: [mcap]
python3-foxglove-sdk-pip:
  '*':
    pip:
      packages: [foxglove-sdk]
python3-canopen-pip:
  '*':
    pip:
      packages: [canopen]
