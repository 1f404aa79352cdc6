"""Write N GaitStates to a bag, then wait to be killed without closing it (crash test helper).

argv: PATH N CHUNK_SIZE. Prints "written N" once the N messages were handed to the writer.
"""
import sys
import time

from gait_support import bag, messages as M, samples, topics as T


def main():
    path, n, chunk = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    w = bag.BagWriter(path, chunk_size=chunk, max_chunk_duration_s=None)
    for i in range(n):
        st = samples.gait_state(i)
        w.write(T.STATE, M.state_to_fields(st), st.stamp_ns)
    print(f"written {n}", flush=True)
    time.sleep(600)


if __name__ == "__main__":
    main()
