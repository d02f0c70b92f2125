#pragma once
// Everything a user of libdslo needs: load a Model, run an Odometry stream.
#include "dslo/config.hpp"
#include "dslo/error.hpp"
#include "dslo/model.hpp"
#include "dslo/odometry.hpp"
#include "dslo/version.hpp"
