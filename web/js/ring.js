// A fixed-capacity, column-oriented ring of the stream's samples, and min/max decimation.
//
// The server sends every control step; the page keeps the last `capacity` rows of the
// columns it plots (Float64Array per column, no per-row allocation) and decimates only
// when drawing, so memory stays flat however long the run goes on.

export class Ring {
  /**
   * @param {string[]} names  columns to keep (each must be in the stream's columns)
   * @param {number} capacity rows kept (the longest plot window divided by the control period)
   */
  constructor(names, capacity) {
    this.names = names;
    this.capacity = Math.max(16, Math.ceil(capacity));
    this.cols = Object.fromEntries(names.map((n) => [n, new Float64Array(this.capacity)]));
    this.start = 0; // index of the oldest row
    this.length = 0;
    this.total = 0; // rows ever pushed since the last clear
    this.version = 0; // bumps on every change, so drawers know when to redraw
  }

  clear() {
    this.start = 0;
    this.length = 0;
    this.total = 0;
    this.version++;
  }

  /** Grow (or shrink) to hold `capacity` rows, keeping the newest. */
  resize(capacity) {
    capacity = Math.max(16, Math.ceil(capacity));
    if (capacity === this.capacity) return;
    const keep = Math.min(this.length, capacity);
    for (const n of this.names) {
      const fresh = new Float64Array(capacity);
      const old = this.cols[n];
      for (let i = 0; i < keep; i++) fresh[i] = old[(this.start + this.length - keep + i) % this.capacity];
      this.cols[n] = fresh;
    }
    this.capacity = capacity;
    this.start = 0;
    this.length = keep;
    this.version++;
  }

  /**
   * Append the stream's rows (arrays in stream column order; null stands for NaN).
   * @param {Array<Array<number|null>>} rows
   * @param {Record<string, number>} index  stream column name -> position in a row
   */
  push(rows, index) {
    const cap = this.capacity;
    const pairs = this.names.map((n) => [this.cols[n], index[n]]);
    for (const row of rows) {
      const at = (this.start + this.length) % cap;
      for (const [col, j] of pairs) {
        const v = j === undefined ? NaN : row[j];
        col[at] = v === null || v === undefined ? NaN : v;
      }
      if (this.length < cap) this.length++;
      else this.start = (this.start + 1) % cap;
    }
    this.total += rows.length;
    this.version++;
  }

  /**
   * Append `n` rows given column by column (typed arrays of the stream's batch; a column
   * the batch lacks is NaN).
   * @param {Record<string, ArrayLike<number>>} cols
   * @param {number} n
   */
  pushColumns(cols, n) {
    const cap = this.capacity;
    const from = Math.max(0, n - cap); // rows before `from` would be overwritten in this same batch
    const write0 = this.start + this.length; // row i goes to (write0 + i) % cap, as pushed one by one
    for (const name of this.names) {
      const dst = this.cols[name];
      const src = cols[name];
      for (let i = from; i < n; i++) dst[(write0 + i) % cap] = src ? src[i] : NaN;
    }
    this.length = Math.min(cap, this.length + n);
    this.start = (((write0 + n - this.length) % cap) + cap) % cap;
    this.total += n;
    this.version++;
  }

  /** Value of column `name` at logical position i (0 = oldest). */
  at(name, i) {
    return this.cols[name][(this.start + i) % this.capacity];
  }

  /** Last value of a column (NaN when empty). */
  last(name) {
    return this.length ? this.at(name, this.length - 1) : NaN;
  }

  /** First logical position whose `t` is > t1 (binary search; t increases). */
  upperBound(t1) {
    let lo = 0;
    let hi = this.length;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (this.at("t", mid) <= t1) lo = mid + 1;
      else hi = mid;
    }
    return lo;
  }

  /** Drop the rows from time `t` (s) on (a fork replaces them); keeps the older ones. */
  truncateFrom(t) {
    const keep = this.lowerBound(t);
    if (keep === this.length) return;
    this.total -= this.length - keep;
    this.length = keep;
    this.version++;
  }

  /**
   * Rows [i0, i1) as a read-only ring sharing this one's storage (no copy): what the plots
   * draw of a past moment. Valid until this ring is written again.
   */
  slice(i0, i1) {
    const view = Object.create(Ring.prototype);
    view.names = this.names;
    view.capacity = this.capacity;
    view.cols = this.cols;
    view.start = (this.start + i0) % this.capacity;
    view.length = Math.max(0, i1 - i0);
    view.total = this.total - (this.length - i1); // so that total - length is row i0's global index
    view.version = this.version;
    return view;
  }

  /** First logical position whose `t` is >= t0 (binary search; t increases). */
  lowerBound(t0) {
    let lo = 0;
    let hi = this.length;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (this.at("t", mid) < t0) lo = mid + 1;
      else hi = mid;
    }
    return lo;
  }
}

/**
 * Decimate rows [i0, i1) of `ring` for drawing into `out` (reused arrays).
 * Rows are grouped in buckets of `per` rows (a power of two, so that the grouping is the
 * same from frame to frame and the picture does not shimmer as the window scrolls); each
 * bucket contributes two points carrying, for every series, its minimum and maximum in the
 * bucket in the order they occurred, so no peak is lost. With few enough rows every row is
 * drawn as it is.
 *
 * @param {Ring} ring
 * @param {string[]} names series columns (x is always `t`)
 * @param {number} i0
 * @param {number} i1
 * @param {number} buckets at most about this many buckets
 * @param {{x: Float64Array, ys: Float64Array[]}} out scratch, grown as needed
 * @returns {number} number of points written
 */
export function decimate(ring, names, i0, i1, buckets, out) {
  const n = Math.max(0, i1 - i0);
  const grow = (size) => {
    if (!out.x || out.x.length < size || out.ys.length !== names.length) {
      out.x = new Float64Array(size);
      out.ys = names.map(() => new Float64Array(size));
    }
  };
  const cap = ring.capacity;
  const t = ring.cols.t;
  const cols = names.map((nm) => ring.cols[nm]);
  if (n <= 2 * buckets) {
    grow(Math.max(n, 16));
    for (let k = 0; k < n; k++) {
      const j = (ring.start + i0 + k) % cap;
      out.x[k] = t[j];
      for (let s = 0; s < cols.length; s++) out.ys[s][k] = cols[s][j];
    }
    return n;
  }
  let per = 1;
  while (per * buckets < n) per *= 2;
  grow(2 * (Math.ceil(n / per) + 2));
  const offset = ring.total - ring.length; // global index of logical position 0
  let w = 0;
  let a = i0;
  while (a < i1) {
    const g = offset + a;
    const e = Math.min(i1, a + (per - (g % per)));
    const ja = (ring.start + a) % cap;
    const je = (ring.start + e - 1) % cap;
    out.x[w] = t[ja];
    out.x[w + 1] = t[je];
    for (let s = 0; s < cols.length; s++) {
      const col = cols[s];
      let mn = Infinity;
      let mx = -Infinity;
      let imn = 0;
      let imx = 0;
      for (let i = a; i < e; i++) {
        const v = col[(ring.start + i) % cap];
        if (v < mn) {
          mn = v;
          imn = i;
        }
        if (v > mx) {
          mx = v;
          imx = i;
        }
      }
      if (mn === Infinity) {
        out.ys[s][w] = NaN; // every value NaN: keep the gap
        out.ys[s][w + 1] = NaN;
      } else if (imn <= imx) {
        out.ys[s][w] = mn;
        out.ys[s][w + 1] = mx;
      } else {
        out.ys[s][w] = mx;
        out.ys[s][w + 1] = mn;
      }
    }
    w += 2;
    a = e;
  }
  return w;
}
