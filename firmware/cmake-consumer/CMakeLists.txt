# A user's own CMake project that consumes an installed lmsel export through find_package,
# with flags of its own (fast math included: only lmsel.c needs strict ones, and keeps them
# private). make test-firmware-package builds it against the export's examples/robot.c.
cmake_minimum_required(VERSION 3.13)
project(consumer C)
find_package(lmsel CONFIG REQUIRED)
add_executable(consumer ${LMSEL_EXAMPLE})
target_compile_options(consumer PRIVATE -std=c99 -Wall -Wextra -Wpedantic -Werror -ffast-math)
target_link_libraries(consumer PRIVATE lmsel::lmsel)
