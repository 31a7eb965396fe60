"""Peer of serve/benches/explore.rs: the same SQL in Python's sqlite3 (in process, no HTTP),
on the same catalog, to put the server's figures beside the bare query's on a shared machine."""
import json, sqlite3, statistics, sys, time

db = sqlite3.connect(f"file:{sys.argv[1]}/catalog.sqlite?mode=ro", uri=True)
queries = {
    "peaks": ("SELECT class, peak_t, count(*), total(support) FROM class_trends WHERE run_id = 1 "
              "AND peak_t IS NOT NULL GROUP BY peak_t, class", ()),
    "cell": ("SELECT class, a, b, peak_t, peak_value, support, objects, mean_trend FROM class_trends "
             "WHERE run_id = 1 AND peak_t = ? AND class = ? ORDER BY abs(peak_value) DESC, class, a, b", (6, "c05")),
    "trend_mean": ("SELECT class, a, b, peak_t, peak_value, support, objects, mean_trend FROM class_trends "
                   "WHERE run_id = 1 AND class = ? AND a IN (?, ?) AND b IN (?, ?) "
                   "ORDER BY abs(peak_value) DESC, class, a, b", ("c05", "s03", "s07", "s03", "s07")),
    "top": ("SELECT class, a, b, peak_t, peak_value, support, objects, mean_trend FROM class_trends "
            "WHERE run_id = 1 AND class = ? ORDER BY abs(peak_value) DESC, class, a, b LIMIT 10", ("c05",)),
}
for name, (sql, args) in queries.items():
    times = []
    end = time.time() + 5
    while time.time() < end:
        t0 = time.perf_counter()
        rows = db.execute(sql, args).fetchall()
        json.dumps([list(r) for r in rows])
        times.append(time.perf_counter() - t0)
    print(f"peer {name}: median {statistics.median(times) * 1000:.3f} ms over {len(times)} runs")
