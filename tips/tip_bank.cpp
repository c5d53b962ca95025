#include "tips/tip_bank.hpp"
