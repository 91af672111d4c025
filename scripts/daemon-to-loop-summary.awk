# Summary of the gens.txt of scripts/daemon-to-loop.sh (one line per
# generation: number, paths, plan seconds, removed, added, how). Per kind
# of plan: full plans, incremental replans that changed something, and
# generations with no element changed beyond the tolerances (only the
# commit is sent); then per block of 20 generations.
{
    kind = ($6 == "full") ? "full" : (($4 + $5) == 0 ? "unchanged" : "incremental")
    n[kind]++; t[kind] += $3; m[kind] += $4 + $5 + 1
    if ($3 > mx[kind]) mx[kind] = $3
    b = int(($1 - 1) / 20); if (b > last) last = b
    bn[b]++; bt[b] += $3; bm[b] += $4 + $5 + 1; bp[b] += $2; if (kind == "full") bf[b]++
}
END {
    split("full incremental unchanged", order, " ")
    for (i = 1; i <= 3; i++) {
        k = order[i]
        if (n[k] > 0)
            printf "  %-11s %4d generations, plan time mean %.3f s (max %.3f s), messages mean %.0f\n", k, n[k], t[k] / n[k], mx[k], m[k] / n[k]
    }
    for (b = 0; b <= last; b++)
        printf "  generations %3d-%3d: plan time mean %.3f s, messages mean %.0f, paths mean %.0f, %d full\n", 20 * b + 1, 20 * b + bn[b], bt[b] / bn[b], bm[b] / bn[b], bp[b] / bn[b], bf[b]
}
