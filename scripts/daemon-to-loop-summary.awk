# Per kind of plan, from the gens.txt of scripts/daemon-to-loop.sh (one
# line per generation: number, paths, plan seconds, removed, added, how):
# full plans, incremental replans that changed something, and generations
# with no element changed beyond the tolerances (only the commit is sent).
{
    kind = ($6 == "full") ? "full" : (($4 + $5) == 0 ? "unchanged" : "incremental")
    n[kind]++; t[kind] += $3; m[kind] += $4 + $5 + 1
    if ($3 > mx[kind]) mx[kind] = $3
}
END {
    split("full incremental unchanged", order, " ")
    for (i = 1; i <= 3; i++) {
        k = order[i]
        if (n[k] > 0)
            printf "  %-11s %4d generations, plan time mean %.3f s (max %.3f s), messages mean %.0f\n", k, n[k], t[k] / n[k], mx[k], m[k] / n[k]
    }
}
