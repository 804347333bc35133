# Parses the stage contract's arguments into IN, OUT, P, WORK, METRICS, RESUME, THREADS;
# INS[name] holds every path of a repeated --in, one per line; SHARD the
# --shard role (I/N or merge/N), PARTS[name] a merge's share outputs, one per line.
declare -A IN OUT P INS PARTS
WORK="" METRICS="" RESUME=0 SHARD="" THREADS=""
while [ $# -gt 0 ]; do
    case $1 in
        --in) IN[${2%%=*}]=${2#*=}; INS[${2%%=*}]+="${2#*=}"$'\n'; shift 2 ;;
        --out) OUT[${2%%=*}]=${2#*=}; shift 2 ;;
        --param) P[${2%%=*}]=${2#*=}; shift 2 ;;
        --work) WORK=$2; shift 2 ;;
        --metrics) METRICS=$2; shift 2 ;;
        --resume) RESUME=1; shift ;;
        --shard) SHARD=$2; shift 2 ;;
        --shard-part) PARTS[${2%%=*}]+="${2#*=}"$'\n'; shift 2 ;;
        --threads) THREADS=$2; shift 2 ;;
        --progress) shift 2 ;;
        *) echo "unknown argument $1" >&2; exit 2 ;;
    esac
done
