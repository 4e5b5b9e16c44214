import json, sys, glob, numpy as np
d = sys.argv[1]
probes = sorted(glob.glob(f'{d}/probe_*.json'), key=lambda p: int(p.split('_')[-1][:-5]))
pol = [json.loads(l) for l in open(f'{d}/policy_timer.jsonl')]
ev = {}
for t, k, x in pol:
    ev.setdefault(k, []).append((t, x))
ticks = np.array([t for t, _ in ev['tick_start']])
tends = np.array([t for t, _ in ev['tick_end']])
for name, p in zip(('idle', 'learning'), probes):
    pr = json.load(open(p))
    arr = np.array([a for a, _ in pr['arrivals']])
    stopped = np.array([s for _, s in pr['arrivals']])
    lo, hi = arr[10], arr[-1]
    sel = (ticks > lo - 0.05) & (ticks < hi)
    tk = ticks[sel]
    # nominal grid: fit t = t0 + k*T robustly
    k = np.round((tk - tk[0]) / 0.1)
    resid = tk - tk[0] - k * 0.1
    base = np.percentile(resid, 5)
    late = (resid - base) * 1e3
    tj = np.abs(np.diff(tk) * 1e3 - 100)
    aj = np.abs(np.diff(arr[10:]) * 1e3 - 100)
    print(f'== {name}: {len(arr)} arrivals, {len(tk)} ticks; tick-start jitter p50/p99/max '
          f'{np.percentile(tj,50):.2f}/{np.percentile(tj,99):.2f}/{tj.max():.2f}; arrival jitter p99 {np.percentile(aj,99):.2f}')
    print(f'   tick lateness p50/p99/max {np.percentile(late,50):.2f}/{np.percentile(late,99):.2f}/{late.max():.2f} ms')
    dur = []
    for t in tk:
        j = np.searchsorted(tends, t)
        if j < len(tends): dur.append((tends[j]-t)*1e3)
    dur = np.array(dur)
    print(f'   tick duration p50/p99/max {np.percentile(dur,50):.2f}/{np.percentile(dur,99):.2f}/{dur.max():.2f}')
    # arrival delay after tick start
    dl = []
    for a in arr[10:]:
        j = np.searchsorted(tk, a) - 1
        if j >= 0: dl.append((a - tk[j]) * 1e3)
    dl = np.array(dl)
    print(f'   arrival after tick start p50/p99/max {np.percentile(dl,50):.2f}/{np.percentile(dl,99):.2f}/{dl.max():.2f}')
    # worst periods by arrival
    order = np.argsort(aj)[::-1][:15]
    allev = sorted((t, kk, x) for t, kk, x in pol if kk not in ('tick_end',))
    ts = np.array([e[0] for e in allev])
    epi = pr['events']
    for i in sorted(order):
        a0, a1 = arr[10 + i], arr[11 + i]
        j = np.searchsorted(tk, a1) - 1
        tl = late[j] if j >= 0 else float('nan')
        near = [(round((t - a1) * 1e3, 1), kk) for t, kk, x in allev[np.searchsorted(ts, a1 - 0.12):np.searchsorted(ts, a1 + 0.005)] if kk not in ('scan', 'tick_start')]
        ep = [(round((t - a1) * 1e3), kk) for t, kk in epi if abs(t - a1) < 1.0]
        print(f'  period {i}: {aj[i]:.2f} ms  stopped={bool(stopped[11+i])} tick_late={tl:.2f} dur_to_arrival={(a1-tk[j])*1e3:.2f} near={near} ep={ep}')
    # classify periods
    health = np.zeros(aj.size, bool); loadp = np.zeros(aj.size, bool)
    ls = np.array([t for t, _ in ev.get('load_start', [])]); le = np.array([t for t, _ in ev.get('load_end', [])])
    for i in range(aj.size):
        a0, a1 = arr[10+i], arr[11+i]
        for a in (a0, a1):
            j = np.searchsorted(tk, a) - 1
            if j >= 0 and late[j] > 1.0: health[i] = True
            if ls.size and np.any((ls < a) & (le > a - 0.02)): loadp[i] = True
    rest = ~health & ~loadp
    def q(x): return f'{np.percentile(x,99):.2f} (n={x.size})' if x.size else '-'
    print(f'   p99: all {q(aj)}; without late-tick periods {q(aj[~health])}; without load periods {q(aj[~loadp])}; neither {q(aj[rest])}; late-tick frac {health.mean():.3f}, load frac {loadp.mean():.3f}')
    idx = np.where(rest)[0]
    worst = idx[np.argsort(aj[idx])[::-1][:12]]
    out = []
    for i in sorted(worst):
        a0, a1 = arr[10+i], arr[11+i]
        j0 = np.searchsorted(tk, a0) - 1; j1 = np.searchsorted(tk, a1) - 1
        out.append(f'{i}:{aj[i]:.2f} late {late[j0]:.2f}/{late[j1]:.2f} deliv {(a0-tk[j0])*1e3:.2f}/{(a1-tk[j1])*1e3:.2f}')
    print('   rest worst:', '; '.join(out))
