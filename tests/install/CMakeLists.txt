# A project outside the tree that uses the installed package
# (tests/scripts/run_install_check.sh configures it against an install prefix).
cmake_minimum_required(VERSION 3.25)
project(glacier_consumer LANGUAGES CXX)
find_package(glacier 0.1 REQUIRED)
add_executable(consumer consumer.cpp)
target_link_libraries(consumer PRIVATE glacier::app)
