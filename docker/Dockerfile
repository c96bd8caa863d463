# The deformo image: the binaries (agent, sim-world, mission, deformo-router) and the shared libraries
# they link, on nothing. There is no registry to pull a base image from, and a runtime that
# needs only glibc does not need one: `docker/build.sh` lays out `rootfs/` (binaries stripped,
# the libraries `ldd` lists, the dynamic loader) and this file copies it in.
#
# No shell, no package manager, no user database: the binaries find their own addresses
# (`--listen-subnet`), and commands are given in exec form.
FROM scratch
COPY rootfs/ /
ENV PATH=/usr/local/bin \
    RUST_LOG=info,zenoh=warn
WORKDIR /records
CMD ["mission", "--help"]
