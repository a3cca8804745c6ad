# Copyright 2026 flapper_ros developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

# The subset of simulation_interfaces (Jazzy) that flapper_sim serves, built for rclpy only:
# the C type supports and the Python bindings, no C++ (about half the time of the full set).
cmake_minimum_required(VERSION 3.21)
project(simulation_interfaces C CXX)

find_package(ament_cmake_core REQUIRED)
# The ament index lookups (which type supports exist) read AMENT_PREFIX_PATH; pip's build
# environment does not set it: the prefix that holds ament_cmake_core is the one.
if(NOT DEFINED ENV{AMENT_PREFIX_PATH})
  get_filename_component(_prefix "${ament_cmake_core_DIR}/../../.." ABSOLUTE)
  set(ENV{AMENT_PREFIX_PATH} "${_prefix}")
endif()
find_package(rosidl_cmake REQUIRED)
# Instead of rosidl_default_generators, which brings every generator the ament index knows
# (the C++ ones too): only what rclpy loads, in the order they run.
set(_generators
  rosidl_generator_type_description
  rosidl_generator_c
  rosidl_typesupport_introspection_c
  rosidl_typesupport_fastrtps_c
  rosidl_typesupport_c
  rosidl_generator_py)
foreach(_generator ${_generators})
  find_package(${_generator} REQUIRED)
endforeach()
find_package(builtin_interfaces REQUIRED)
find_package(action_msgs REQUIRED)
# The message packages found above register the C++ generators too (their exported
# dependencies): keep the generators of this list alone.
set(_extensions "")
foreach(_extension ${AMENT_EXTENSIONS_rosidl_generate_idl_interfaces})
  string(REGEX REPLACE ":.*" "" _package "${_extension}")
  if(_package IN_LIST _generators)
    list(APPEND _extensions "${_extension}")
  endif()
endforeach()
set(AMENT_EXTENSIONS_rosidl_generate_idl_interfaces ${_extensions})

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Result.msg"
  "msg/SimulationState.msg"
  "msg/SimulatorFeatures.msg"
  "srv/GetSimulationState.srv"
  "srv/GetSimulatorFeatures.srv"
  "srv/ResetSimulation.srv"
  "srv/SetSimulationState.srv"
  "srv/StepSimulation.srv"
  "action/SimulateSteps.action"
  DEPENDENCIES builtin_interfaces action_msgs
)

# The wheels' Python bindings (builtin_interfaces::builtin_interfaces__rosidl_generator_py
# and the like) list the include directory of the machine that built them
# (/opt/python/cp311-cp311/include/python3.11), which does not exist here: CMake refuses to
# generate with it.  Drop the directories that do not exist from every imported target.
get_directory_property(_imported IMPORTED_TARGETS)
foreach(_target ${_imported})
  get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(_dirs)
    set(_existing "")
    foreach(_dir ${_dirs})
      if(_dir MATCHES "^\\$<" OR EXISTS "${_dir}")
        list(APPEND _existing "${_dir}")
      endif()
    endforeach()
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_existing}")
  endif()
endforeach()

ament_package()
