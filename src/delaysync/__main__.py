from .cli import main

if __name__ == "__main__":  # not in a spawned worker (Dask, multiprocessing), which imports this as __mp_main__
    raise SystemExit(main())
