#!/usr/bin/env bash
# The documentation: README.md is the front door (at most 200 lines), every
# relative link of every page reaches an existing file and heading, and the
# column lists the pages quote are the code's.
. "$(dirname "$0")/lib.sh"
cd "$ROOT"
pages=(README.md docs/*.md stages/*/README.md)
n=$(wc -l <README.md)
check "README.md is the front door: $n lines (at most 200)" test "$n" -le 200

# GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens
slugs() { grep -E '^#+ ' "$1" | sed -E 's/^#+ //' | tr 'A-Z' 'a-z' | LC_ALL=C sed -E 's/\xe2\x80\x94//g; s/[^a-z0-9 _-]//g; s/ /-/g'; }
bad=""
links=0
for p in "${pages[@]}"; do
    dir=$(dirname "$p")
    while IFS= read -r target; do
        links=$((links + 1))
        file=${target%%#*}
        anchor=""
        case $target in *'#'*) anchor=${target#*#} ;; esac
        if [ -z "$file" ]; then f=$p; else f=$dir/$file; fi
        if [ ! -e "$f" ]; then bad="$bad $p->$target(no file)"; continue; fi
        if [ -n "$anchor" ] && ! slugs "$f" | grep -qxF -- "$anchor"; then bad="$bad $p->$target(no heading)"; fi
    done < <(grep -oE '\]\([^)]+\)' "$p" | sed -E 's/^\]\(//; s/\)$//' | grep -vE '^[a-z]+://')
done
check "every relative link of the ${#pages[@]} pages ($links links) reaches a file and a heading" test -z "$bad"
[ -z "$bad" ] || echo "   broken:$bad"
check "the README's index links every stage folder's README" eval 'for s in stages/*/README.md; do grep -qF "($s)" README.md || exit 1; done'

# the column lists the pages quote, against the code's header
cols=$(grep -oE '#define SAMPLES_HEADER "[^"]*"' stages/sample/main.c | sed -E 's/.*"(.*)"/\1/; s/\\t/, /g')
doc=$(tr '\n' ' ' <docs/formats.md | grep -oE '\*\*samples\*\* — a folder with `index.tsv` \([^)]*\)' | sed -E 's/.*\((.*)\)/\1/; s/`//g; s/ +/ /g')
check "formats.md lists samples' index.tsv columns as the code writes them ($cols)" test "$doc" = "$cols"
schema=$(grep -E '^  index.tsv:' schemas/artifacts/samples.yaml | sed -E 's/.*: "(.*)"/\1/; s/ \([^)]*\)//g')
check "... and so does its artifact schema" test "$schema" = "$cols"
for st in watertight extract; do
    hdr=$(grep -oE '#define REPORT_HEADER "[^"]*"' stages/$st/main.c | sed -E 's/.*"(.*)"/\1/; s/\\t/ /g')
    missing=""
    for c in $hdr; do grep -qF "\`$c\`" stages/$st/README.md || missing="$missing $c"; done
    check "stages/$st/README.md names every report.tsv column the code writes" test -z "$missing"
    [ -z "$missing" ] || echo "   not named:$missing"
done
