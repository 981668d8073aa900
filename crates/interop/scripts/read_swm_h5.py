"""Reads an HDF5 dataset the way stable-worldmodel does (h5py + hdf5plugin) and prints one JSON
line per column: name, dtype, shape, filters and a checksum, so a test can compare a file that
`fastlewm dataset export-h5` wrote with the dataset it came from. Usage: python read_swm_h5.py FILE.h5
"""

import json
import sys

import h5py
import hdf5plugin  # noqa: F401  (registers the Blosc filter)
import numpy as np


def main():
    with h5py.File(sys.argv[1], "r") as f:
        for name in sorted(f.keys()):
            ds = f[name]
            data = ds[()]
            finite = np.nan_to_num(data.astype(np.float64), nan=0.0)
            print(json.dumps({
                "name": name,
                "dtype": str(ds.dtype),
                "shape": list(ds.shape),
                "chunks": list(ds.chunks) if ds.chunks else None,
                "filters": sorted(str(k) for k in ds._filters.keys()),
                "sum": float(finite.sum()),
                "nans": int(np.isnan(data.astype(np.float64)).sum()),
            }))
        print(json.dumps({"env": f.attrs.get("env").decode() if isinstance(f.attrs.get("env"), bytes) else f.attrs.get("env")}))


if __name__ == "__main__":
    main()
