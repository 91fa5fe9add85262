# Environment of the isolation-control workspace, for bash:
#     source env.sh        (from any directory; run `make setup` first)
# Activates .venv (the pinned ROS 2 Jazzy wheels), overlays the colcon install/
# space, keeps all DDS traffic on loopback (unless ISO_DDS_PROFILE says otherwise,
# see below) and puts the installed executables
# (install/<pkg>/lib/<pkg>/) on PATH. Everything is found relative to this file.
# ROS_DOMAIN_ID is left as it is; unset means domain 0. Tests pick their own.

_iso_root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"

# colcon's setup scripts read unset variables: no `set -u` while sourcing.
case "$-" in *u*) _iso_nounset=1; set +u ;; *) _iso_nounset= ;; esac

if [ ! -x "$_iso_root/.venv/bin/python" ]; then
    echo "env.sh: $_iso_root/.venv is missing: run 'make setup' first" >&2
    [ -n "$_iso_nounset" ] && set -u
    unset _iso_root _iso_nounset
    return 1 2>/dev/null || exit 1
fi

# shellcheck disable=SC1091
source "$_iso_root/.venv/bin/activate"

# The ROS wheels install their ament index and share/ into the venv prefix:
# ament_index (package lookup, rmw implementation lookup, ros2 CLI) needs it on
# AMENT_PREFIX_PATH, CMake on CMAKE_PREFIX_PATH.
_iso_prepend() {  # _iso_prepend VAR DIR: put DIR first in VAR, once, no empty entries
    local var="$1" dir="$2" out="" part
    local -a parts=()
    IFS=':' read -r -a parts <<< "${!var:-}"
    for part in "${parts[@]}"; do
        if [ -n "$part" ] && [ "$part" != "$dir" ]; then out="${out:+$out:}$part"; fi
    done
    export "$var=$dir${out:+:$out}"
}
_iso_prepend AMENT_PREFIX_PATH "$VIRTUAL_ENV"
_iso_prepend CMAKE_PREFIX_PATH "$VIRTUAL_ENV"

if [ -f "$_iso_root/install/setup.bash" ]; then
    # shellcheck disable=SC1091
    source "$_iso_root/install/setup.bash"
    for _iso_dir in "$_iso_root"/install/*/lib/*; do
        # only install/<pkg>/lib/<pkg>: where ament_python puts executables
        _iso_pkg="$(basename "$(dirname "$(dirname "$_iso_dir")")")"
        if [ -d "$_iso_dir" ] && [ "$(basename "$_iso_dir")" = "$_iso_pkg" ]; then
            _iso_prepend PATH "$_iso_dir"
        fi
    done
    unset _iso_dir _iso_pkg
else
    echo "env.sh: $_iso_root/install is missing: run 'make setup' to build the workspace" >&2
fi

# colcon's scripts leave an empty entry (= the current directory) when a path
# variable was empty before: drop empty entries.
for _iso_var in LD_LIBRARY_PATH PYTHONPATH; do
    if [ -n "${!_iso_var:-}" ]; then
        _iso_val="$(printf '%s' "${!_iso_var}" | tr -s ':' | sed -e 's/^://' -e 's/:$//')"
        export "$_iso_var=$_iso_val"
    fi
done
unset _iso_var _iso_val

# DDS: Fast DDS with an XML profile that names every address it may use.
# ISO_DDS_PROFILE picks the profile:
#   unset, empty or "loopback" (the default): config/fastdds_loopback.xml, only a
#       UDPv4 transport whitelisted to 127.0.0.1 plus shared memory, unicast
#       discovery to 127.0.0.1: nothing leaves the host.
#   "lab": rig PC and workstations on a lab network (docs/lab_network.md; what
#       that exposes: docs/safety.md). ISO_DDS_ADDRESS is this host's address on
#       the rig network, ISO_DDS_PEERS the other hosts' (spaces or commas; may be
#       empty on the rig PC). tools/dds_profile.py fills them into
#       config/fastdds_lab_network.xml and writes the result under log/dds/
#       (git-ignored; regenerated at every source, one file per setting, so two
#       shells with different peers do not overwrite each other's).
#   a path to an .xml file: that profile as it is (a hand-edited copy of
#       config/fastdds_lab_network.xml, say).
# Anything wrong keeps the loopback profile (fails closed: nothing leaves the
# host) and makes `source env.sh` return 1.
# ROS_AUTOMATIC_DISCOVERY_RANGE is SYSTEM_DEFAULT on purpose, not LOCALHOST:
# with LOCALHOST, rmw_fastrtps_cpp 8.4 (Jazzy) adds a UDPv4 transport of its
# own on top of the profile, which binds send sockets to 0.0.0.0 and to the
# machine's other addresses and tries to listen on 0.0.0.0 (seen with ss and
# strace). SYSTEM_DEFAULT leaves the profile alone (and ignores ROS_STATIC_PEERS).
_iso_dds_status=0
_iso_profile=
case "${ISO_DDS_PROFILE:-loopback}" in
    loopback)
        _iso_profile="$_iso_root/config/fastdds_loopback.xml" ;;
    lab)
        if [ -z "${ISO_DDS_ADDRESS:-}" ]; then
            echo "env.sh: ISO_DDS_PROFILE=lab needs ISO_DDS_ADDRESS, this host's address" \
                 "on the rig network (docs/lab_network.md)" >&2
        else
            _iso_profile="$(python "$_iso_root/tools/dds_profile.py" \
                --template "$_iso_root/config/fastdds_lab_network.xml" \
                --address "$ISO_DDS_ADDRESS" --peer "${ISO_DDS_PEERS:-}" \
                --out-dir "$_iso_root/log/dds")" || _iso_profile=
        fi ;;
    *)
        if [ -f "$ISO_DDS_PROFILE" ]; then
            # absolute: processes started from another directory must find it too
            _iso_profile="$(cd "$(dirname "$ISO_DDS_PROFILE")" && pwd -P)"
            _iso_profile="$_iso_profile/$(basename "$ISO_DDS_PROFILE")"
        else
            echo "env.sh: ISO_DDS_PROFILE=$ISO_DDS_PROFILE: not 'loopback', 'lab' or an" \
                 "existing profile file" >&2
        fi ;;
esac
if [ -z "$_iso_profile" ]; then
    echo "env.sh: DDS stays on loopback (config/fastdds_loopback.xml)" >&2
    _iso_profile="$_iso_root/config/fastdds_loopback.xml"
    _iso_dds_status=1
elif [ "$_iso_profile" != "$_iso_root/config/fastdds_loopback.xml" ]; then
    echo "env.sh: DDS profile $_iso_profile (not loopback only; docs/safety.md)" >&2
fi
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
export FASTRTPS_DEFAULT_PROFILES_FILE="$_iso_profile"
export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
unset ROS_LOCALHOST_ONLY ROS_STATIC_PEERS  # LOCALHOST_ONLY=1 would switch rcl to LOCALHOST
export ISO_WS_ROOT="$_iso_root"

# What a ROS 2 Jazzy install's setup script sets (its ros_environment package) and tools
# read: `ros2 doctor` fails its platform checks without them, and rosdep and some
# launch files look at ROS_DISTRO. The venv's wheels are Jazzy's, so they are set, not
# inherited.
export ROS_DISTRO=jazzy ROS_VERSION=2 ROS_PYTHON_VERSION=3

# numpy's BLAS single-threaded unless the caller says otherwise: the suite's matrices are
# 6x6 to 80x80, too small to share, and BLAS threads spinning on a busy 2-core machine
# take the cores the control loop and the law's design need (docs/performance.md: a
# discrete design takes 15 ms single-threaded, 60 ms with two threads beside other work).
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"

unset -f _iso_prepend
[ -n "$_iso_nounset" ] && set -u
unset _iso_root _iso_nounset _iso_profile
if [ "$_iso_dds_status" != 0 ]; then
    unset _iso_dds_status
    return 1 2>/dev/null || true
fi
unset _iso_dds_status
